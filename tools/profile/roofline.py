#!/usr/bin/env python3
"""Roofline table of one PPO training iteration (issue #17 item 2): each phase's flops per env
step, its time per env step, the GFLOPS it achieves and their fraction of the machine's peak.

usage: build/otter_bench --summary --threads W | /usr/bin/python3 tools/profile/roofline.py --workers W
       /usr/bin/python3 tools/profile/roofline.py --workers W summary.txt

Input: the key=value lines of `otter_bench --summary` (train_steps_per_second and the phases'
*_percent). Flops are counted, not measured:
  * the env step: --env-flops per env step (1147: docs/performance.md, "Flops of one env step",
    counted with tools/profile/count_flops.py);
  * policy inference in the rollout: the actor's and the critic's forward pass per env step;
  * the update: --epochs forward and backward passes of both networks per sample (each sample of
    the rollout is used once per epoch);
  * GAE and "other" (rollout bookkeeping): time only.
A Linear layer of in x out costs 2 in out flops forward (multiply-adds, bias adds not counted),
2 in out for its weight gradient and 2 in out for its input gradient (not for the first layer,
whose input is the observation). tanh and the loss's elementwise work are not counted: they are
transcendental or memory-bound, and small against the GEMMs.
Peak: --peak-gflops per core (bench_peak: 205.5 float on this machine) times the cores a phase
runs on (the env step: one OpenMP thread; inference and update: the learner workers).
"""
import argparse
import sys


def mlp_flops(sizes):
    """(forward, backward) flops per sample of an MLP with layer sizes [in, h1, ..., out]."""
    fwd = bwd = 0
    for k, (i, o) in enumerate(zip(sizes, sizes[1:])):
        fwd += 2 * i * o
        bwd += 2 * i * o + (2 * i * o if k > 0 else 0)
    return fwd, bwd


def phase_flops(obs, hidden, act, epochs, env_flops):
    """Flops per env step of each phase."""
    a_f, a_b = mlp_flops([obs, *hidden, act])
    c_f, c_b = mlp_flops([obs, *hidden, 1])
    return {
        "env step": env_flops,
        "policy inference": a_f + c_f,
        "GAE": None,
        "update": epochs * (a_f + a_b + c_f + c_b),
        "other": None,
    }


def read_summary(lines):
    kv = {}
    for line in lines:
        k, sep, v = line.strip().partition("=")
        if sep:
            try:
                kv[k] = float(v)
            except ValueError:
                pass
    return kv


def table(kv, flops, workers, peak):
    sps = kv["train_steps_per_second"]
    step_ns = 1e9 / sps
    keys = {"env step": "env_step_percent", "policy inference": "policy_inference_percent",
            "GAE": "gae_percent", "update": "update_percent", "other": "other_percent"}
    rows = []
    total_f = 0
    for name, key in keys.items():
        share = kv.get(key, float("nan")) / 100
        t_ns = share * step_ns
        f = flops[name]
        cores = 1 if name == "env step" else workers
        if f is None or t_ns <= 0:
            rows.append((name, "-", t_ns, share, "-", "-"))
            continue
        total_f += f
        gflops = f / t_ns  # flops per ns = GFLOPS
        rows.append((name, f"{f / 1e3:.1f} k", t_ns, share, f"{gflops:.1f}", f"{100 * gflops / (peak * cores):.1f} %"))
    total = total_f / step_ns
    out = [f"train_steps_per_second {sps / 1e3:.0f} k, {workers} learner worker(s), peak {peak:g} GFLOPS per core",
           "",
           "| phase | flops per env step | time per env step | share | GFLOPS | of peak |",
           "|---|---:|---:|---:|---:|---:|"]
    for name, f, t_ns, share, g, p in rows:
        out.append(f"| {name} | {f} | {t_ns:.0f} ns | {100 * share:.1f} % | {g} | {p} |")
    out.append(f"| **iteration** | {total_f / 1e3:.1f} k | {step_ns:.0f} ns | 100 % | {total:.1f} | "
               f"{100 * total / (peak * workers):.1f} % |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("summary", nargs="?", help="otter_bench --summary output (default: stdin)")
    ap.add_argument("--workers", type=int, default=2, help="learner workers of the measurement (--threads)")
    ap.add_argument("--obs", type=int, default=10, help="observation size (case 3, measured current: 10)")
    ap.add_argument("--hidden", default="64,64", help="hidden layer sizes of actor and critic")
    ap.add_argument("--act", type=int, default=2, help="action size")
    ap.add_argument("--epochs", type=int, default=4, help="PPO epochs per iteration")
    ap.add_argument("--env-flops", type=float, default=1147, help="flops of one env step")
    ap.add_argument("--peak-gflops", type=float, default=205.5, help="float peak of one core")
    a = ap.parse_args()
    if a.workers < 1:
        ap.error("--workers must be at least 1")
    lines = open(a.summary).readlines() if a.summary else sys.stdin.readlines()
    kv = read_summary(lines)
    if "train_steps_per_second" not in kv:
        sys.exit("roofline.py: no train_steps_per_second in the input (otter_bench --summary output expected)")
    hidden = [int(h) for h in a.hidden.split(",") if h]
    print(table(kv, phase_flops(a.obs, hidden, a.act, a.epochs, a.env_flops), a.workers, a.peak_gflops))


if __name__ == "__main__":
    main()
