"""tools/plot_training.py --table --learners: the learner comparison's rows (tools/compare_learners.sh)
from a run directory's metrics.csv, its evaluated checkpoints and its final evaluations."""
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
TOOL = os.path.join(HERE, "..", "..", "tools", "plot_training.py")


def summary(path, docked, episodes, **extra):
    os.makedirs(path)
    with open(os.path.join(path, "summary.json"), "w") as f:
        json.dump({"episodes": episodes, "success_rate": docked / episodes, "success_wilson95": [0, 1],
                   "outcomes": {"docked": docked}, **extra}, f)


def fake_run(root, name, curve):
    """metrics.csv (an iteration every 30 s, 128 updates each) and evals/iter_N for (iteration, success)."""
    d = os.path.join(root, name)
    os.makedirs(d)
    with open(os.path.join(d, "metrics.csv"), "w") as f:
        f.write("iteration,global_step,wall_s,sps,success_rate,mean_return,minibatches\n")
        for it in range(1, 11):
            f.write(f"{it},{it * 1000000},{30.0 * it},1,0.5,1.0,128\n")
    for it, s in curve:
        summary(os.path.join(d, "evals", f"iter_{it:06d}"), int(200 * s), 200)
    return d


def table(*specs, suites=("thesis-7.1",)):
    flags = [a for s in suites for a in ("--suite", s)]
    p = subprocess.run([sys.executable, TOOL, "--table", "--learners", *flags, *specs],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return p.stdout.splitlines()


def test_learner_rows_hold_the_curve_and_the_final_evaluations(tmp_path):
    d = fake_run(str(tmp_path), "td3_s1", [(1, 0.1), (2, 0.5), (4, 0.96), (8, 0.9), (10, 1.0)])
    summary(os.path.join(d, "eval_thesis-7.1"), 5, 5)
    summary(os.path.join(d, "eval_random"), 987, 1000, max_abs_u={"median": 1.234}, mean_abs_dn_dt={"median": 41.6})
    rows = table(d + "=td3 s1")
    assert len(rows) == 3
    cells = [c.strip() for c in rows[2].strip("|").split("|")]
    # wall 30 s per iteration: 1 min = iteration 2 (50 %), 2 min = iteration 4 (96 %), 4 min = 8 (90 %).
    assert cells == ["td3 s1", "10.0 M", "1280", "50, 96, 90, 100 %", "2.0 min, 4.0 M steps", "5/5", "987",
                     "1.23", "42"]


def test_a_run_without_final_evaluations_or_95_percent_says_so(tmp_path):
    d = fake_run(str(tmp_path), "ppo_s2", [(3, 0.2), (10, 0.94)])
    cells = [c.strip() for c in table(d)[2].strip("|").split("|")]
    assert cells[0] == "ppo_s2"
    assert cells[3] == "-, 20, 20, 94 %"
    assert cells[4] == "not reached"
    assert cells[5:] == ["-", "-", "-", "-"]


def test_several_suites_get_a_column_each_and_collisions_are_counted(tmp_path):
    d = fake_run(str(tmp_path), "ddpg_s1", [(10, 0.97)])
    summary(os.path.join(d, "eval_thesis-7.2"), 45, 46, collisions={"episodes": 3, "events": 4})
    summary(os.path.join(d, "eval_current-grid"), 270, 270, collisions={"episodes": 0, "events": 0})
    summary(os.path.join(d, "eval_random"), 990, 1000, collisions={"episodes": 12, "events": 12})
    rows = table(d, suites=("thesis-7.2", "current-grid"))
    head = [c.strip() for c in rows[0].strip("|").split("|")]
    assert head[5:8] == ["thesis-7.2", "current-grid", "random (1000)"]
    assert rows[1].count("---") == len(head)
    cells = [c.strip() for c in rows[2].strip("|").split("|")]
    assert cells[5:8] == ["45/46 (3 coll.)", "270/270", "990 (12 coll.)"]
