#!/usr/bin/env python3
"""Learning curves of otter_train runs: success rate and mean return of the episodes that ended
in each iteration, against wall time and env steps; and, where RUN_DIR/evals/iter_N/summary.json
exist (otter_eval of checkpoints/iter_N.pt, see tools/learning_curves.sh), the held-out success of
those checkpoints with its Wilson 95 % interval, at the wall time and step count of iteration N.

usage: /usr/bin/python3 tools/plot_training.py --out curve.png RUN_DIR[=LABEL] [RUN_DIR[=LABEL] ...]
       /usr/bin/python3 tools/plot_training.py --table RUN_DIR[=LABEL] ...   (markdown summary)
       /usr/bin/python3 tools/plot_training.py --table --learners --suite thesis-7.2 --suite current-grid RUN_DIR=LABEL ...
           (one row per run with its final policy's RUN_DIR/eval_<suite> for each --suite and
           eval_random results, collisions with the dock counted; tools/compare_learners.sh)
--group colours the runs by the first word of their labels (e.g. "td3 s1", "td3 s2": one colour
for td3) and names each group once in the legend.

Note: the training success rate counts the episodes that happened to end within an iteration, a
sample biased towards short (successful) episodes; judge policies with otter_eval.
"""
import argparse
import csv
import glob
import json
import os
import re
import statistics



def read(run_dir):
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    col = lambda k: [float(r[k]) if r[k] not in ("", "nan") else float("nan") for r in rows]  # noqa: E731
    return col("wall_s"), col("global_step"), col("success_rate"), col("mean_return")


def read_evals(run_dir):
    """[(iteration, wall_s, global_step, success, lo, hi)] of the evaluated checkpoints, by iteration."""
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = {int(r["iteration"]): r for r in csv.DictReader(f)}
    out = []
    for path in glob.glob(os.path.join(run_dir, "evals", "iter_*", "summary.json")):
        it = int(re.search(r"iter_(\d+)", path).group(1))
        if it not in rows:
            continue
        with open(path) as f:
            j = json.load(f)
        lo, hi = j["success_wilson95"]
        out.append((it, float(rows[it]["wall_s"]), int(rows[it]["global_step"]), j["success_rate"], lo, hi))
    return sorted(out)


def load_run(spec):
    """(run dir, label, metrics.csv rows, evaluated checkpoints) of RUN_DIR[=LABEL]."""
    run, _, label = spec.partition("=")
    with open(os.path.join(run, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    return run, label or os.path.basename(run.rstrip("/")), rows, read_evals(run)


def success_over_time(ev, digits):
    """Held-out success of the last checkpoint evaluated by 1, 2 and 4 minutes, and of the last."""
    def at(minutes):
        done = [e for e in ev if e[1] <= 60 * minutes]
        return f"{100 * done[-1][3]:.{digits}f}" if done else "-"

    end = f"{100 * ev[-1][3]:.{digits}f}" if ev else "-"
    return f"{at(1)}, {at(2)}, {at(4)}, {end} %"


def first_at(ev, level):
    """(wall_s, env steps) of the first evaluated checkpoint at or above level, or None."""
    e = next((e for e in ev if e[3] >= level), None)
    return (e[1], e[2]) if e else None


def table(specs):
    print("| run | iterations | env steps | median steps/s | held-out success at 1, 2, 4 min, end | first >= 90 % |")
    print("|---|---|---|---|---|---|")
    for spec in specs:
        _, label, rows, ev = load_run(spec)
        sps = statistics.median(float(r["sps"]) for r in rows) if rows else float("nan")
        first = first_at(ev, 0.9)
        first_s = f"{first[0] / 60:.1f} min, {first[1] / 1e6:.0f} M steps" if first else "not reached"
        steps = int(rows[-1]["global_step"]) if rows else 0
        print(f"| {label} | {len(rows)} | {steps / 1e6:.1f} M | {sps / 1e3:.0f} k | {success_over_time(ev, 1)} | {first_s} |")


def learners_table(specs, suites):
    """One row per run: training, held-out success over time, its final policy's evaluations on each
    of suites and on 1000 random episodes (docked/episodes, and (N coll.) where N episodes touched
    the dock's body)."""
    def load(run, name):
        try:
            with open(os.path.join(run, f"eval_{name}", "summary.json")) as f:
                return json.load(f)
        except FileNotFoundError:
            return None

    def med(j, k, fmt):
        v = (j or {}).get(k) or {}
        return fmt.format(v["median"]) if v.get("median") is not None else "-"

    def docked(j, of=True):
        if not j:
            return "-"
        out = f"{j['outcomes']['docked']}/{j['episodes']}" if of else f"{j['outcomes']['docked']}"
        coll = (j.get("collisions") or {}).get("episodes", 0)
        return out + (f" ({coll} coll.)" if coll else "")

    print("| run | env steps | gradient updates | held-out success at 1, 2, 4 min, end | first >= 95 % | "
          + " | ".join(suites) + " | random (1000) | peak abs(u), median episode [m/s] | "
          "mean abs(dn/dt), median episode [rad/s²] |")
    print("|---|---|---|---|---|" + "---|" * len(suites) + "---|---|---|")
    for spec in specs:
        run, label, rows, ev = load_run(spec)
        steps = int(rows[-1]["global_step"]) if rows else 0
        # Off-policy rows report the updates of their iteration in `minibatches` (PPO: minibatch steps).
        updates = sum(int(float(r["minibatches"] or 0)) for r in rows)
        f95 = first_at(ev, 0.95)
        f95 = f"{f95[0] / 60:.1f} min, {f95[1] / 1e6:.1f} M steps" if f95 else "not reached"
        rnd = load(run, "random")
        cols = " | ".join(docked(load(run, s)) for s in suites)
        print(f"| {label} | {steps / 1e6:.1f} M | {updates} | {success_over_time(ev, 0)} | {f95} | {cols} | "
              f"{docked(rnd, of=False)} | {med(rnd, 'max_abs_u', '{:.2f}')} | {med(rnd, 'mean_abs_dn_dt', '{:.0f}')} |")


def smooth(v, k=5):
    out = []
    for i in range(len(v)):
        w = [x for x in v[max(0, i - k + 1): i + 1] if x == x]
        out.append(sum(w) / len(w) if w else float("nan"))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out")
    ap.add_argument("--table", action="store_true", help="print a markdown summary instead of plotting")
    ap.add_argument("--learners", action="store_true", help="with --table: the learner comparison's table")
    ap.add_argument("--suite", action="append",
                    help="with --learners: a suite evaluated besides random (repeatable; default thesis-7.1)")
    ap.add_argument("--group", action="store_true", help="one colour per first word of the labels")
    ap.add_argument("--episodes", type=int, default=1000, help="random episodes per checkpoint (axis label)")
    ap.add_argument("runs", nargs="+")
    a = ap.parse_args()
    if a.table:
        learners_table(a.runs, a.suite or ["thesis-7.1"]) if a.learners else table(a.runs)
        return
    if not a.out:
        ap.error("--out is required unless --table")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    evals = {spec: read_evals(spec.partition("=")[0]) for spec in a.runs}
    with_evals = any(evals.values())
    nrows = 3 if with_evals else 2
    fig, axes = plt.subplots(nrows, 2, figsize=(11, 3.5 * nrows), sharey="row")
    groups = {}
    for k, spec in enumerate(a.runs):
        run, _, label = spec.partition("=")
        t, steps, succ, ret = read(run)
        label = label or os.path.basename(run.rstrip("/"))
        color = f"C{k}"
        if a.group:
            g = label.split()[0]
            seen = g in groups
            color = groups.setdefault(g, f"C{len(groups)}")
            label = None if seen else g
        minutes = [x / 60 for x in t]
        msteps = [x / 1e6 for x in steps]
        r0 = 1 if with_evals else 0
        axes[r0][0].plot(minutes, [100 * s for s in smooth(succ)], label=label, color=color)
        axes[r0][1].plot(msteps, [100 * s for s in smooth(succ)], label=label, color=color)
        axes[r0 + 1][0].plot(minutes, smooth(ret), label=label, color=color)
        axes[r0 + 1][1].plot(msteps, smooth(ret), label=label, color=color)
        ev = evals[spec]
        if ev:
            y = [100 * e[3] for e in ev]
            err = [[100 * (e[3] - e[4]) for e in ev], [100 * (e[5] - e[3]) for e in ev]]
            axes[0][0].errorbar([e[1] / 60 for e in ev], y, yerr=err, marker="o", ms=3, capsize=2,
                                label=label, color=color)
            axes[0][1].errorbar([e[2] / 1e6 for e in ev], y, yerr=err, marker="o", ms=3, capsize=2,
                                label=label, color=color)
    r0 = 1 if with_evals else 0
    if with_evals:
        axes[0][0].set_ylabel(f"held-out success [%]\n({a.episodes} random episodes)")
    axes[r0][0].set_ylabel("training success [%]")
    axes[r0 + 1][0].set_ylabel("mean episode return")
    axes[-1][0].set_xlabel("wall time [min]")
    axes[-1][1].set_xlabel("env steps [M]")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    for r in range(r0 + 1):
        axes[r][0].axhline(90, color="grey", ls=":", lw=1)
        axes[r][1].axhline(90, color="grey", ls=":", lw=1)
    axes[0][0].legend(loc="lower right")
    fig.suptitle("otter_train learning curves (training: episodes ending in each iteration, 5-iteration mean)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)


if __name__ == "__main__":
    main()
