#!/usr/bin/python3
"""Success of one recipe over its seeds: the README's 5-seed table rows.

    /usr/bin/python3 tools/seed_table.py ROOT/POLICY [--header]
    /usr/bin/python3 tools/seed_table.py --record RUN_DIR RESULTS/POLICY/seed_S
    /usr/bin/python3 tools/seed_table.py --best SUITE ROOT/POLICY

ROOT/POLICY holds seed_<S>/ directories as scripts/reproduce.sh writes them: an otter_train run
directory with eval/<suite>/summary.json per evaluated suite, or its record (below). Prints, per
suite, one Markdown row: seeds, mean success, the worst seed with its success and 95 % Wilson
interval, and the per-seed figures; then the time to 95 %, the training budget and wall time.
The `validation` suite (the shipping choice) is left out of the rows.

--record copies the small results of a finished run into a directory the repository keeps:
eval/<suite>/summary.json, time_to_95.txt, config.toml, run.json (final env steps, wall time,
mean env steps/s) and curve.csv (the held-out learning curve of reproduce.sh's curve/).
--best prints the seed whose final checkpoint docks the most episodes of SUITE (ties: the lower
seed). Standard library only.
"""
import csv
import glob
import json
import math
import os
import shutil
import sys


def wilson(k, n, z=1.959963984540054):
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = p + z * z / (2 * n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return ((c - h) / d, (c + h) / d)


def seed_dirs(root):
    """seed_N directories only (a run in progress has its seed_N.log beside them)."""
    return sorted((p for p in glob.glob(os.path.join(root, "seed_*"))
                   if os.path.isdir(p) and p.rsplit("_", 1)[1].isdigit()), key=lambda p: int(p.rsplit("_", 1)[1]))


def final_budget(sd):
    """(env steps, wall s) of a run: its record's run.json, else the last row of metrics.csv."""
    rj = os.path.join(sd, "run.json")
    if os.path.exists(rj):
        with open(rj) as fh:
            r = json.load(fh)
        return int(r["global_step"]), float(r["wall_s"])
    m = os.path.join(sd, "metrics.csv")
    if os.path.exists(m):
        with open(m) as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            return int(rows[-1]["global_step"]), float(rows[-1]["wall_s"])
    return None


def record(run, dst):
    budget = final_budget(run)
    if not glob.glob(os.path.join(run, "eval", "*", "summary.json")):
        print(f"seed_table.py: {run} has no eval/<suite>/summary.json", file=sys.stderr)
        return 1
    # A new record replaces the old one whole (a rerun of a seed, or a run that replaces figures
    # transcribed from a lost one), so no stale summary or transcribed.json is counted beside it.
    # SOURCE stays: it says where the shipped model of that seed came from.
    if os.path.isdir(dst):
        for name in os.listdir(dst):
            if name != "SOURCE":
                path = os.path.join(dst, name)
                shutil.rmtree(path) if os.path.isdir(path) else os.remove(path)
    os.makedirs(dst, exist_ok=True)
    for f in sorted(glob.glob(os.path.join(run, "eval", "*", "summary.json"))):
        d = os.path.join(dst, "eval", os.path.basename(os.path.dirname(f)))
        os.makedirs(d, exist_ok=True)
        shutil.copyfile(f, os.path.join(d, "summary.json"))
    for name in ("time_to_95.txt", "config.toml"):
        if os.path.exists(os.path.join(run, name)):
            shutil.copyfile(os.path.join(run, name), os.path.join(dst, name))
    if budget is not None:  # (an evaluation of a kept checkpoint alone has no training record)
        steps, wall = budget
        with open(os.path.join(dst, "run.json"), "w") as fh:
            json.dump({"global_step": steps, "wall_s": wall, "env_steps_per_s": steps / wall if wall > 0 else 0.0},
                      fh, indent=1)
            fh.write("\n")
    walls = {}
    m = os.path.join(run, "metrics.csv")
    if os.path.exists(m):
        with open(m) as fh:
            walls = {int(r["iteration"]): (int(r["global_step"]), float(r["wall_s"])) for r in csv.DictReader(fh)}
    curve = []
    for f in glob.glob(os.path.join(run, "curve", "iter_*", "summary.json")):
        it = int(os.path.basename(os.path.dirname(f))[len("iter_"):])
        with open(f) as fh:
            s = json.load(fh)
        step, wall = walls.get(it, (-1, float("nan")))
        curve.append((it, step, wall, s["outcomes"]["docked"], s["episodes"]))
    if curve:
        with open(os.path.join(dst, "curve.csv"), "w") as fh:
            fh.write("iteration,global_step,wall_s,docked,episodes\n")
            for row in sorted(curve):
                fh.write("%d,%d,%.1f,%d,%d\n" % row)
    print(f"recorded {run} in {dst}")
    return 0


def best(suite, root):
    scored = []
    for sd in seed_dirs(root):
        f = os.path.join(sd, "eval", suite, "summary.json")
        if os.path.exists(f):
            with open(f) as fh:
                scored.append((-json.load(fh)["outcomes"]["docked"], int(sd.rsplit("_", 1)[1])))
    if not scored:
        print(f"seed_table.py: no seed in {root} has eval/{suite}", file=sys.stderr)
        return 1
    print(min(scored)[1])
    return 0


def main(argv):
    if len(argv) == 4 and argv[1] == "--record":
        return record(argv[2], argv[3])
    if len(argv) == 4 and argv[1] == "--best":
        return best(argv[2], argv[3])
    args = [a for a in argv[1:] if not a.startswith("--")]
    if len(args) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    root = args[0].rstrip("/")
    policy = os.path.basename(root)
    seeds = seed_dirs(root)
    if not seeds:
        print(f"seed_table.py: no seed_* directories in {root}", file=sys.stderr)
        return 1
    per_suite = {}
    budget = []
    transcribed = set()
    for sd in seeds:
        seed = int(sd.rsplit("_", 1)[1])
        for f in sorted(glob.glob(os.path.join(sd, "eval", "*", "summary.json"))):
            with open(f) as fh:
                s = json.load(fh)
            name = os.path.basename(os.path.dirname(f))
            if name == "validation":
                continue
            per_suite.setdefault(name, []).append((seed, s["outcomes"]["docked"], s["episodes"], s))
        tj = os.path.join(sd, "transcribed.json")
        if os.path.exists(tj):  # figures of a lost run, copied from where they were published
            with open(tj) as fh:
                t = json.load(fh)
            if t.get("docked"):
                transcribed.add(seed)
            for name, (k, n) in t.get("docked", {}).items():
                per_suite.setdefault(name, []).append((seed, int(k), int(n), None))
        b = final_budget(sd)
        if b is not None:
            budget.append((seed, b[0], b[1]))
    if "--header" in argv:
        print("| policy | suite | seeds | mean success | worst seed: docked | worst 95 % CI | per seed |")
        print("|---|---|---|---|---|---|---|")
    for name in sorted(per_suite):
        rows = per_suite[name]
        rates = [k / n for _, k, n, _ in rows]
        worst = min(rows, key=lambda r: r[1] / r[2])
        lo, hi = wilson(worst[1], worst[2])
        rows.sort(key=lambda r: r[0])
        per_seed = ", ".join(f"{seed}{'*' if seed in transcribed else ''}: {k}/{n}" for seed, k, n, _ in rows)
        label = "random, fresh draws (seed 1000+S)" if name == "random-fresh" else name
        print(f"| {policy} | {label} | {len(rows)} | {100 * sum(rates) / len(rates):.1f} % | "
              f"seed {worst[0]}: {worst[1]}/{worst[2]} ({100 * worst[1] / worst[2]:.1f} %) | "
              f"{100 * lo:.1f}-{100 * hi:.1f} % | {per_seed} |")
    if transcribed:
        print(f"\n* seeds {', '.join(map(str, sorted(transcribed)))}: figures of a run whose directory was lost, "
              f"transcribed from where they were published (seed_S/transcribed.json says where)")
    times, steps95 = [], []
    for sd in seeds:
        f = os.path.join(sd, "time_to_95.txt")
        tj = os.path.join(sd, "transcribed.json")
        if os.path.exists(f):
            txt = open(f).read().strip()
            reached = txt[:1].isdigit()
            times.append(float(txt.split(" s,")[0]) if reached else math.inf)
            steps95.append(float(txt.split(", ")[1].split()[0]) if reached else math.inf)
        elif os.path.exists(tj):
            with open(tj) as fh:
                t = json.load(fh)
            if "time_to_95_min" in t:
                times.append(60 * float(t["time_to_95_min"]))
                steps95.append(1e6 * float(t["time_to_95_env_steps_millions"]))
    if times:
        med = lambda v: (sorted(v)[len(v) // 2] if len(v) % 2 else (sorted(v)[len(v) // 2 - 1] + sorted(v)[len(v) // 2]) / 2)
        show = lambda v: "not reached" if math.isinf(v) else f"{v / 60:.1f} min"
        show_m = lambda v: "not reached" if math.isinf(v) else f"{v / 1e6:.0f} M"
        print(f"\n{policy}: time to >= 95 % held-out success (1000 random episodes, seed 2): median {show(med(times))} "
              f"over {len(times)} seeds ({', '.join(show(v) for v in times)}); in env steps median {show_m(med(steps95))} "
              f"({', '.join(show_m(v) for v in steps95)})")
    if budget:
        steps = sorted({b[1] for b in budget})
        walls = [b[2] / 60 for b in budget]
        print(f"\n{policy}: {len(budget)} runs, {', '.join(f'{s / 1e6:.0f} M' for s in steps)} env steps each, "
              f"training wall time {min(walls):.1f}-{max(walls):.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
