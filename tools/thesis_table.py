#!/usr/bin/python3
"""Markdown table of otter_eval results beside the thesis's (docs/docking-task.md §10).

    /usr/bin/python3 tools/thesis_table.py [--no-command] EVAL_DIR [EVAL_DIR ...]

Each EVAL_DIR is an otter_eval --out directory (its summary.json is read). Prints one row per
suite group: the thesis's result where it has one, ours (docked/episodes with the 95 % Wilson
interval, median time to dock, median peak surge speed, mean |dn/dt|, saturated fraction, the
episodes that hit the dock's solid body with the median speed at first contact) and the command
that reproduces it. Standard library only.
"""
import json
import os
import sys

# The thesis's results per (suite, group); docking-task.md §10.
THESIS = {
    ("thesis-7.1", "thesis-7.1"): "PPO 5/5, DDPG 5/5 (case 1)",
    ("thesis-case2", "thesis-case2"): "50/50, final abs(e_psi) < 18° (case 2)",
    ("thesis-7.2", "Vc0.40_b180"): "7/9, unknown current (starts 8, 9 end behind the dock)",
    ("thesis-7.2", "Vc0.20_b140"): "unknown current: docks only from the side the current comes from",
    ("thesis-7.2", "Vc0.20_b220"): "unknown current: docks only from the side the current comes from",
    ("thesis-7.2", "Vc0.40_b120"): "9/9, measured current",
    ("thesis-7.2", "Vc0.40_b240"): "9/9, measured current",
    ("thesis-7.2", "Vc0.50_b180"): "6/9, measured current (starts 1-3 fail)",
    ("current-grid", "*"): "— (not in the thesis)",
    ("random", "random"): "— (§11: a plain PPO reaches 73-78 %)",
}


def pct(x):
    return "—" if x is None else f"{100 * x:.0f} %"


def fmt_num(x, f="{:.1f}"):
    return "—" if x is None else f.format(x)


def collisions(s):
    """Episodes with a collision with the dock's body, and the median speed at first contact
    (docking-task.md §8; summaries older than the solid dock have none)."""
    c = s.get("collisions")
    if c is None:
        return "—"
    if c["episodes"] == 0:
        return "0"
    return f"{c['episodes']}, {c['speed_at_contact']['median']:.2f} m/s"


def smoothness(s):
    """Median time to dock, median peak abs(u) (older summaries have none), mean abs(dn/dt),
    saturated, collisions."""
    peak = s.get("max_abs_u", {}).get("median")
    return [fmt_num(s["time_to_dock_s"]["median"]), fmt_num(peak), fmt_num(s["mean_abs_dn_dt"]["mean"], "{:.0f}"),
            pct(s["saturated_fraction"]["mean"]), collisions(s)]


def main(argv):
    show_cmd = "--no-command" not in argv
    argv = [a for a in argv if a != "--no-command"]
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    print("| policy | suite | current | thesis | ours: docked | 95 % CI | median time to dock [s] | "
          "peak abs(u) [m/s] | mean abs(dn/dt) [rad/s²] | saturated | hit the dock: episodes, "
          "median speed at contact |" + (" command |" if show_cmd else ""))
    print("|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if show_cmd else ""))
    for d in argv[1:]:
        with open(os.path.join(d, "summary.json")) as f:
            s = json.load(f)
        policy = (f"scripted LOS ({s.get('config_name', '?')})" if s.get("policy_kind") == "scripted"
                  else os.path.basename(s["policy"]))
        suite = s["suite"]
        groups = s["groups"] if suite != "current-grid" else [
            {"name": "all 30 currents", "episodes": s["episodes"], "docked": s["outcomes"]["docked"],
             "success_wilson95": s["success_wilson95"], "current_speed": None, "current_dir_deg": None}]
        for g in groups:
            key = (suite, g["name"]) if (suite, g["name"]) in THESIS else (suite, "*")
            thesis = THESIS.get(key, "—")
            v, b = g.get("current_speed"), g.get("current_dir_deg")
            if v is None:
                cur = "grid" if suite == "current-grid" else "random"
            else:
                cur = "none" if v == 0 else f"{v:g} m/s, {b:g}°"
            lo, hi = g["success_wilson95"]
            row = [policy, suite, cur, thesis, f"{g['docked']}/{g['episodes']}", f"{pct(lo)}–{pct(hi)}"]
            if len(groups) == 1:
                row += smoothness(s)
            else:
                row += ["", "", "", "", ""]
            cmd = s.get("command", "").split(" ", 1)
            cmd[0] = os.path.basename(cmd[0])
            if show_cmd:
                row.append("`" + " ".join(cmd) + "`")
            print("| " + " | ".join(row) + " |")
        if len(groups) > 1:  # the whole suite, with the smoothness figures
            lo, hi = s["success_wilson95"]
            row = [policy, suite, "all groups", "", f"{s['outcomes']['docked']}/{s['episodes']}", f"{pct(lo)}–{pct(hi)}",
                   ] + smoothness(s) + ([""] if show_cmd else [])
            print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
