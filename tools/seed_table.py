#!/usr/bin/python3
"""Success of one recipe over its seeds: the README's 5-seed table rows.

    /usr/bin/python3 tools/seed_table.py RUNS/POLICY [--header]

RUNS/POLICY holds seed_<S>/ directories as scripts/reproduce.sh writes them: an otter_train run
directory with eval/<suite>/summary.json per evaluated suite. Prints, per suite, one Markdown row:
seeds, mean success, the worst seed with its success and 95 % Wilson interval, and the per-seed
figures; then the training budget and wall time read from each run's metrics.csv. Standard
library only.
"""
import csv
import glob
import json
import math
import os
import sys


def wilson(k, n, z=1.959963984540054):
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = p + z * z / (2 * n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return ((c - h) / d, (c + h) / d)


def main(argv):
    args = [a for a in argv[1:] if not a.startswith("--")]
    if len(args) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    root = args[0].rstrip("/")
    policy = os.path.basename(root)
    # seed_N directories only (a run in progress has its seed_N.log beside them).
    seeds = sorted((p for p in glob.glob(os.path.join(root, "seed_*"))
                    if os.path.isdir(p) and p.rsplit("_", 1)[1].isdigit()), key=lambda p: int(p.rsplit("_", 1)[1]))
    if not seeds:
        print(f"seed_table.py: no seed_* directories in {root}", file=sys.stderr)
        return 1
    per_suite = {}
    budget = []
    for sd in seeds:
        seed = int(sd.rsplit("_", 1)[1])
        for f in sorted(glob.glob(os.path.join(sd, "eval", "*", "summary.json"))):
            with open(f) as fh:
                s = json.load(fh)
            name = os.path.basename(os.path.dirname(f))
            per_suite.setdefault(name, []).append((seed, s["outcomes"]["docked"], s["episodes"], s))
        m = os.path.join(sd, "metrics.csv")
        if os.path.exists(m):
            with open(m) as fh:
                rows = list(csv.DictReader(fh))
            if rows:
                budget.append((seed, int(rows[-1]["global_step"]), float(rows[-1]["wall_s"])))
    if "--header" in argv:
        print("| policy | suite | seeds | mean success | worst seed: docked | worst 95 % CI | per seed |")
        print("|---|---|---|---|---|---|---|")
    for name in sorted(per_suite):
        rows = per_suite[name]
        rates = [k / n for _, k, n, _ in rows]
        worst = min(rows, key=lambda r: r[1] / r[2])
        lo, hi = wilson(worst[1], worst[2])
        per_seed = ", ".join(f"{seed}: {k}/{n}" for seed, k, n, _ in rows)
        label = "random, fresh draws (seed 1000+S)" if name == "random-fresh" else name
        print(f"| {policy} | {label} | {len(rows)} | {100 * sum(rates) / len(rates):.1f} % | "
              f"seed {worst[0]}: {worst[1]}/{worst[2]} ({100 * worst[1] / worst[2]:.1f} %) | "
              f"{100 * lo:.1f}-{100 * hi:.1f} % | {per_seed} |")
    times = []
    for sd in seeds:
        f = os.path.join(sd, "time_to_95.txt")
        if os.path.exists(f):
            txt = open(f).read().strip()
            times.append(float(txt.split(" s,")[0]) if txt[:1].isdigit() else math.inf)
    if times:
        t = sorted(times)
        med = t[len(t) // 2] if len(t) % 2 else (t[len(t) // 2 - 1] + t[len(t) // 2]) / 2
        show = lambda v: "not reached" if math.isinf(v) else f"{v / 60:.1f} min"
        print(f"\n{policy}: time to >= 95 % held-out success (1000 random episodes, seed 2): median {show(med)} "
              f"over {len(t)} seeds ({', '.join(show(v) for v in times)})")
    if budget:
        steps = sorted({b[1] for b in budget})
        walls = [b[2] / 60 for b in budget]
        print(f"\n{policy}: {len(budget)} runs, {', '.join(f'{s / 1e6:.0f} M' for s in steps)} env steps each, "
              f"training wall time {min(walls):.1f}-{max(walls):.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
