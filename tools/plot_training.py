#!/usr/bin/env python3
"""Learning curves of otter_train runs: success rate and mean return of the episodes that ended
in each iteration, against wall time and env steps.

usage: /usr/bin/python3 tools/plot_training.py --out curve.png RUN_DIR[=LABEL] [RUN_DIR[=LABEL] ...]

Note: the training success rate counts the episodes that happened to end within an iteration, a
sample biased towards short (successful) episodes; judge policies with otter_eval.
"""
import argparse
import csv
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(run_dir):
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    col = lambda k: [float(r[k]) if r[k] not in ("", "nan") else float("nan") for r in rows]  # noqa: E731
    return col("wall_s"), col("global_step"), col("success_rate"), col("mean_return")


def smooth(v, k=5):
    out = []
    for i in range(len(v)):
        w = [x for x in v[max(0, i - k + 1): i + 1] if x == x]
        out.append(sum(w) / len(w) if w else float("nan"))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("runs", nargs="+")
    a = ap.parse_args()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey="row")
    for spec in a.runs:
        run, _, label = spec.partition("=")
        t, steps, succ, ret = read(run)
        label = label or os.path.basename(run.rstrip("/"))
        minutes = [x / 60 for x in t]
        msteps = [x / 1e6 for x in steps]
        axes[0][0].plot(minutes, [100 * s for s in smooth(succ)], label=label)
        axes[0][1].plot(msteps, [100 * s for s in smooth(succ)], label=label)
        axes[1][0].plot(minutes, smooth(ret), label=label)
        axes[1][1].plot(msteps, smooth(ret), label=label)
    axes[0][0].set_ylabel("training success [%]")
    axes[1][0].set_ylabel("mean episode return")
    axes[1][0].set_xlabel("wall time [min]")
    axes[1][1].set_xlabel("env steps [M]")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    axes[0][0].axhline(90, color="grey", ls=":", lw=1)
    axes[0][1].axhline(90, color="grey", ls=":", lw=1)
    axes[0][0].legend(loc="lower right")
    fig.suptitle("otter_train learning curves (episodes ending in each iteration, 5-iteration mean)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)


if __name__ == "__main__":
    main()
