"""tools/profile/roofline.py: the flop counts of the PPO networks and the roofline table built from
an `otter_bench --summary` output."""
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "tools", "profile"))
import roofline  # noqa: E402

TOOL = os.path.join(HERE, "..", "..", "tools", "profile", "roofline.py")


def test_mlp_flops_count_each_layer_forward_and_both_gradients_but_the_inputs():
    # [10, 64, 64, 2]: 640 + 4096 + 128 multiply-adds per sample.
    assert roofline.mlp_flops([10, 64, 64, 2]) == (2 * 4864, 2 * 4864 + 2 * 4224)
    f = roofline.phase_flops(10, [64, 64], 2, 4, 1147)
    assert f["policy inference"] == 2 * (4864 + 4800)
    assert f["update"] == 4 * (2 * 4864 + 2 * 4864 + 2 * 4224 + 2 * 4800 + 2 * 4800 + 2 * 4160)
    assert f["env step"] == 1147 and f["GAE"] is None


def test_table_from_a_summary():
    summary = "\n".join(["env_steps_per_second=58000000", "train_steps_per_second=250000",
                         "env_step_percent=1.00", "policy_inference_percent=6.00", "gae_percent=0.10",
                         "update_percent=88.00", "other_percent=4.90"])
    p = subprocess.run([sys.executable, TOOL, "--workers", "1"], input=summary, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rows = {r.split("|")[1].strip(): [c.strip() for c in r.strip("|").split("|")] for r in p.stdout.splitlines()
            if r.startswith("| ") and not r.startswith("| phase")}
    # 4000 ns per env step; the update: 88 % of it, 3520 ns for 4 x 55 424 flops.
    assert rows["update"][2] == "3520 ns"
    assert rows["update"][4] == f"{4 * 55424 / 3520:.1f}"
    assert rows["GAE"][1] == "-" and rows["GAE"][2] == "4 ns"
    assert rows["**iteration**"][2] == "4000 ns"


def test_missing_input_is_refused():
    p = subprocess.run([sys.executable, TOOL], input="nothing here\n", capture_output=True, text=True)
    assert p.returncode != 0 and "train_steps_per_second" in p.stderr
