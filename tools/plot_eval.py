#!/usr/bin/python3
"""Plots of an otter_eval output directory, in the style of the thesis's figures 7.2-7.23.

    /usr/bin/python3 tools/plot_eval.py DIR

Reads DIR/summary.json, DIR/episodes.csv and DIR/trajectories/ep_XXXX.csv (written by otter_eval)
and writes PNGs into DIR/plots/:

* ned_<group>.png         NED paths (north up, east to the right) with the dock, the operating-area
                          boundary, the acceptance region (e_d <= 1 m, x >= 0) and the current
* timeseries_<group>.png  surge speed, heading error and both propeller commands against time;
                          when the current varies within an episode (current.model =
                          "gauss-markov"), also the true current's speed and direction (the
                          trajectories' current_speed, current_dir_deg)
* thrusters_<group>.png   both propeller commands of one episode (the middle start)
* ned_grid.png            small multiples of the paths, one panel per current (current grid)
* success_heatmap.png     success rate over current speed x direction (current grid)
* starts.png              start positions (and currents) coloured by outcome (random suite)
* faults_timeseries.png   with sensor faults (the faults suite, or [faults].enabled): the true
                          distance e_d and heading error of a few episodes against time, with the
                          faults of each step (the trajectories' faults column) as shaded spans
                          (GNSS dropout, frozen heading, DVL dropout) and ticks (position outliers)
* current_timeseries.png  when the current varies within an episode (the varying-current suite):
                          the true current speed and direction of a few episodes against time,
                          with the episode's initial current dotted

Collisions with the dock's body (episodes.csv's collision_x, collision_y: the first of each episode)
are red stars on every path plot.

Per-group figures are made when a suite has at most 8 groups. Needs matplotlib and numpy (Debian:
python3-matplotlib); exits with status 3 if they are missing, so that otter_eval can warn.
"""
import csv
import json
import math
import os
import sys
import tomllib

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle, Wedge, Polygon, FancyArrowPatch, Patch
    from matplotlib.lines import Line2D
    import numpy as np
except ImportError as exc:  # pragma: no cover
    print(f"plot_eval.py: {exc}", file=sys.stderr)
    sys.exit(3)

OUTCOME_COLOURS = {
    "docked": "#2a9d3f",
    "out_of_bounds": "#d62728",
    "step_limit": "#ff9f1c",
    "diverged": "#7b2cbf",
    "collision": "#8c564b",
}
OUTCOME_LABELS = {
    "docked": "docked",
    "out_of_bounds": "out of bounds",
    "step_limit": "step limit",
    "diverged": "diverged",
    "collision": "collision",
}
COLLISION_MARKER = dict(marker="*", ls="", ms=11, mfc="#e00000", mec="black", mew=0.6)
MAX_PER_EPISODE_COLOURS = 12
MAX_GROUP_FIGURES = 8

plt.rcParams.update(
    {
        "figure.dpi": 110,
        "savefig.dpi": 130,
        "font.size": 9.5,
        "axes.titlesize": 10.5,
        "axes.labelsize": 9.5,
        "legend.fontsize": 8,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "grid.linewidth": 0.6,
        "axes.spines.top": False,
        "axes.spines.right": False,
    }
)


# ---- reading -------------------------------------------------------------------------------------


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def to_float(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return math.nan


def load_traj(path):
    data = np.genfromtxt(path, delimiter=",", names=True)
    return np.atleast_1d(data)


class Run:
    def __init__(self, d):
        self.dir = d
        with open(os.path.join(d, "summary.json")) as f:
            self.summary = json.load(f)
        self.episodes = read_csv(os.path.join(d, "episodes.csv"))
        self.world = parse_world(self.summary.get("config_toml", ""))
        self._traj = {}
        self.groups = []
        for e in self.episodes:
            if e["group"] not in self.groups:
                self.groups.append(e["group"])

    def traj(self, ep):
        i = int(ep["episode"])
        if i not in self._traj:
            p = os.path.join(self.dir, "trajectories", f"ep_{i:04d}.csv")
            self._traj[i] = load_traj(p) if os.path.exists(p) else None
        return self._traj[i]

    def in_group(self, g):
        return [e for e in self.episodes if e["group"] == g]

    def policy_label(self):
        s = self.summary
        p = s.get("policy", "?")
        label = "scripted baseline" if s.get("policy_kind") == "scripted" else os.path.basename(p)
        if not s.get("deterministic", True):
            label += " (stochastic)"
        return label


def parse_world(toml_text):
    """The task values the plots need, from the run's fully resolved config (summary.json's
    config_toml, which otter_eval writes with every key), read with tomllib."""
    c = tomllib.loads(toml_text)
    try:
        world, dock, reward = c["world"], c["dock"], c["reward"]
        return {"x_min": world["x_min"], "x_max": world["x_max"], "y_min": world["y_min"],
                "y_max": world["y_max"], "x_d": world["x_d"], "y_d": world["y_d"],
                "e_d_max": dock["e_d_max"], "dock_x_min": dock["x_min"], "e_psi_max_deg": dock["e_psi_max_deg"],
                "u_max": dock["u_max"], "e_d_near": reward["e_d_near"], "u_d_far": reward["u_d_far"],
                "u_d_near": reward["u_d_near"],
                # the dock's body (outputs of versions before it had keys: the same defaults)
                "body_half_width": dock.get("body_half_width", 1.6), "body_depth": dock.get("body_depth", 2.0)}
    except KeyError as e:
        raise SystemExit(f"plot_eval.py: summary.json's config_toml has no key {e}: not an otter_eval output?")


# ---- drawing helpers -----------------------------------------------------------------------------


def episode_label(e):
    start = int(e.get("start") or 0)
    return f"Ep. {start}" if start > 0 else f"ep {e['episode']}"


def episode_colours(eps):
    if len(eps) <= MAX_PER_EPISODE_COLOURS:
        cmap = plt.get_cmap("tab10" if len(eps) <= 10 else "tab20")
        return [cmap(i % cmap.N) for i in range(len(eps))], True
    return [OUTCOME_COLOURS.get(e["outcome"], "grey") for e in eps], False


def group_current(eps):
    vs = {(to_float(e["current_speed"]), to_float(e["current_dir_deg"])) for e in eps}
    if len(vs) == 1:
        v, b = vs.pop()
        return v, b
    return None


def draw_scene(ax, w, current=None, compact=False):
    """Boundary, dock, acceptance half-disc and e_d = 3 m circle in (east, north) axes."""
    xmin, xmax, ymin, ymax = w["x_min"], w["x_max"], w["y_min"], w["y_max"]
    xd, yd = w["x_d"], w["y_d"]
    ax.add_patch(Rectangle((ymin, xmin), ymax - ymin, xmax - xmin, fill=False, ls="--", lw=1.1,
                           ec="#555555", zorder=1))
    # The dock's solid body (dock.body_half_width, dock.body_depth) behind its face x = x_d.
    bw, bd = w["body_half_width"], w["body_depth"]
    ax.add_patch(Rectangle((yd - bw, xd - bd), 2 * bw, bd, fc="#8d8d8d", ec="#444444", lw=0.8, zorder=2))
    ax.plot([yd - bw, yd + bw], [xd, xd], color="#222222", lw=2.2, zorder=3, solid_capstyle="butt")
    r = w["e_d_max"]
    ax.add_patch(Wedge((yd, xd + w["dock_x_min"]), r, 0, 180, fc="#2a9d3f", alpha=0.22, ec="#2a9d3f",
                       lw=1.0, zorder=2))
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(yd + w["e_d_near"] * np.sin(t), xd + w["e_d_near"] * np.cos(t), ":", color="#777777", lw=0.9,
            zorder=1)
    if not compact:
        ax.annotate("dock", (yd + bw + 0.1, xd - 0.3), fontsize=8, color="#333333", va="center")
        ax.annotate("acceptance\n$e_d \\leq %g$ m, $x \\geq %g$" % (r, w["dock_x_min"]), (yd - 3.25, xd + 0.05),
                    fontsize=7, color="#1d6e2c", va="bottom", ha="center")
        ax.annotate("$e_d = %g$ m" % w["e_d_near"], (yd + 2.15, xd + 2.25), fontsize=7, color="#666666")
    if current is not None and current[0] > 0:
        # The current as a faint field of arrows (beta_c: where it flows, from north, clockwise).
        v, b = current
        dn, de = math.cos(math.radians(b)), math.sin(math.radians(b))
        step = 2.0 if compact else 1.5
        gy, gx = np.meshgrid(np.arange(ymin + step / 2, ymax, step), np.arange(xmin + step / 2, xmax, step))
        L = 0.45 * step * min(1.0, 0.4 + v / 0.5 * 0.6)
        ax.quiver(gy, gx, np.full(gy.shape, de * L), np.full(gx.shape, dn * L), angles="xy", scale_units="xy",
                  scale=1, color="#1f77b4", alpha=0.22, width=0.004 if compact else 0.003, headwidth=4,
                  headlength=4, zorder=0.5, pivot="middle")
    ax.set_xlim(ymin - 0.5, ymax + 0.5)
    ax.set_ylim(xmin - 0.7, xmax + 0.5)
    ax.set_aspect("equal")


def collided(e):
    return int(e.get("collisions") or 0) > 0


def draw_collisions(ax, eps, ms=11):
    """A red star where each episode first hit the dock's body; True if any."""
    hits = [e for e in eps if collided(e)]
    if hits:
        ax.plot([to_float(e["collision_y"]) for e in hits], [to_float(e["collision_x"]) for e in hits],
                zorder=7, **dict(COLLISION_MARKER, ms=ms))
    return bool(hits)


def collision_handle(eps):
    k = sum(collided(e) for e in eps)
    return Line2D([0], [0], **COLLISION_MARKER, label=f"collision with the dock ({k})")


def draw_heading_glyph(ax, y, x, psi_deg, colour, size=0.35):
    """A small boat-shaped triangle at (east y, north x) pointing along psi."""
    p = math.radians(psi_deg)
    fwd = np.array([math.sin(p), math.cos(p)])  # (east, north)
    side = np.array([fwd[1], -fwd[0]])
    c = np.array([y, x])
    pts = [c + fwd * size, c - fwd * size * 0.6 + side * size * 0.45, c - fwd * size * 0.6 - side * size * 0.45]
    ax.add_patch(Polygon(pts, closed=True, fc=colour, ec="black", lw=0.4, zorder=5))


def outcome_legend_handles(eps):
    present = [o for o in OUTCOME_COLOURS if any(e["outcome"] == o for e in eps)]
    return [Line2D([0], [0], color=OUTCOME_COLOURS[o], lw=2,
                   label=f"{OUTCOME_LABELS[o]} ({sum(e['outcome'] == o for e in eps)})") for o in present]


def title_for(run, group, eps):
    n = len(eps)
    k = sum(e["outcome"] == "docked" for e in eps)
    cur = group_current(eps)
    suite = run.summary.get("suite", "")
    head = suite if group == suite else f"{suite}  {group}"
    cur_s = ""
    if cur is not None and (cur[0] > 0 or group.startswith("Vc")):
        cur_s = f", $V_c$ = {cur[0]:.2g} m/s, $\\beta_c$ = {cur[1]:g}°"
        if group.startswith("Vc"):
            head = suite
    return f"{head}: {k}/{n} docked{cur_s}\n{run.policy_label()}"


# ---- figures -------------------------------------------------------------------------------------


def fig_ned(run, group, eps, path):
    fig, ax = plt.subplots(figsize=(7.6, 7.0))
    draw_scene(ax, run.world, group_current(eps))
    colours, per_ep = episode_colours(eps)
    many = not per_ep
    order = list(zip(eps, colours))
    if many:  # failures drawn last, on top of the (faint) successes
        order.sort(key=lambda ec: ec[0]["outcome"] != "docked")
    thin = len(eps) > 200
    for e, c in order:
        t = run.traj(e)
        if t is None or len(t) == 0:
            continue
        ok = e["outcome"] == "docked"
        lw_many = (0.45 if thin else 0.8) if ok else (0.7 if thin else 0.9)
        a_many = (0.3 if thin else 0.5) if ok else 0.75
        ax.plot(t["y"], t["x"], color=c, lw=lw_many if many else 1.5, alpha=a_many if many else 0.95,
                label=f"{episode_label(e)}" + ("" if ok else f" ({OUTCOME_LABELS.get(e['outcome'], e['outcome'])})"),
                zorder=4)
        if not many:
            draw_heading_glyph(ax, t["y"][0], t["x"][0], t["psi_deg"][0], c)
            fy, fx = t["y"][-1], t["x"][-1]
            if ok:
                ax.plot(fy, fx, "o", ms=4.5, mfc=c, mec="black", mew=0.5, zorder=6)
            else:
                ax.plot(fy, fx, "X", ms=7, mfc=c, mec="black", mew=0.5, zorder=6)
        else:
            ax.plot(t["y"][0], t["x"][0], ".", color=c, ms=3, zorder=5)
    any_hit = draw_collisions(ax, eps)
    ax.set_xlabel("East y [m]")
    ax.set_ylabel("North x [m]")
    ax.set_title(title_for(run, group, eps))
    extra = [Line2D([0], [0], marker="o", ls="", mfc="white", mec="black", label="end: docked"),
             Line2D([0], [0], marker="X", ls="", mfc="white", mec="black", ms=7, label="end: failed")]
    if per_ep:
        handles, _ = ax.get_legend_handles_labels()
        handles += extra
    else:
        handles = outcome_legend_handles(eps)
    if any_hit:
        handles.append(collision_handle(eps))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), framealpha=0.9, handlelength=1.5,
              borderaxespad=0)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


MAX_TIMESERIES = 60


def subset_for_timeseries(eps):
    """At most MAX_TIMESERIES episodes: up to a third failures, the rest spread over the others."""
    if len(eps) <= MAX_TIMESERIES:
        return eps
    fail = [e for e in eps if e["outcome"] != "docked"]
    ok = [e for e in eps if e["outcome"] == "docked"]
    nf = min(len(fail), MAX_TIMESERIES // 3)
    no = MAX_TIMESERIES - nf
    pick = lambda xs, n: [xs[int(i * len(xs) / n)] for i in range(n)] if n < len(xs) else xs
    chosen = pick(fail, nf) + pick(ok, no)
    chosen.sort(key=lambda e: int(e["episode"]))
    return chosen


def break_wraps(a, jump=180.0):
    """NaN where an angle wraps (so the line is not drawn across the plot)."""
    a = np.array(a, dtype=float)
    if len(a) > 1:
        idx = np.where(np.abs(np.diff(a)) > jump)[0]
        a = np.insert(a, idx + 1, np.nan)
        return a, idx
    return a, np.array([], dtype=int)


def current_series(t):
    """(speed [m/s], direction [deg]) of a trajectory's rows (the true current of the step into
    each row), or None for a trajectory written without these columns."""
    if t is None or len(t) == 0 or "current_speed" not in (t.dtype.names or ()):
        return None
    return np.array(t["current_speed"], dtype=float), np.array(t["current_dir_deg"], dtype=float)


def current_varies(t):
    c = current_series(t)
    return c is not None and (np.ptp(c[0]) > 0 or np.ptp(c[1]) > 0)


def fig_timeseries(run, group, eps_all, path):
    w = run.world
    eps = subset_for_timeseries(eps_all)
    # Two more panels for the true current when it varies within an episode of the group.
    varying = any(current_varies(run.traj(e)) for e in eps)
    rows = 6 if varying else 4
    fig, axs = plt.subplots(rows, 1, figsize=(8.0, 9.0 if rows == 4 else 12.0), sharex=True)
    colours, per_ep = episode_colours(eps) if len(eps_all) <= MAX_PER_EPISODE_COLOURS else \
        ([OUTCOME_COLOURS.get(e["outcome"], "grey") for e in eps], False)
    many = not per_ep
    lw, alpha = (0.7, 0.45) if many else (1.2, 0.95)
    tmax = 0.0
    for e, c in zip(eps, colours):
        t = run.traj(e)
        if t is None or len(t) == 0:
            continue
        tmax = max(tmax, float(t["t"][-1]))
        axs[0].plot(t["t"], t["u"], color=c, lw=lw, alpha=alpha, label=episode_label(e))
        ep, idx = break_wraps(t["e_psi_deg"])
        axs[1].plot(np.insert(np.array(t["t"], dtype=float), idx + 1, np.nan), ep, color=c, lw=lw, alpha=alpha)
        # Row 0 holds the initial propeller state, not a command.
        axs[2].plot(t["t"][1:], t["n_left"][1:], color=c, lw=lw * 0.8, alpha=alpha)
        axs[3].plot(t["t"][1:], t["n_right"][1:], color=c, lw=lw * 0.8, alpha=alpha)
        cur = current_series(t) if varying else None
        if cur is not None:
            axs[4].plot(t["t"], cur[0], color=c, lw=lw * 0.8, alpha=alpha)
            axs[5].plot(t["t"], cur[1], color=c, lw=lw * 0.8, alpha=alpha)
    for u_ref, lab in ((w["u_d_far"], "$u_d$ far"), (w["u_d_near"], "$u_d$ near")):
        axs[0].axhline(u_ref, color="black", ls="--", lw=0.9, alpha=0.7)
        axs[0].annotate(lab, (1.0, u_ref), xycoords=("axes fraction", "data"), xytext=(3, 0),
                        textcoords="offset points", fontsize=7, va="center")
    axs[0].set_ylabel("surge u [m/s]")
    lim = w["e_psi_max_deg"]
    axs[1].axhspan(-lim, lim, color="#2a9d3f", alpha=0.08, lw=0)
    axs[1].axhline(0, color="black", lw=0.6, alpha=0.6)
    axs[1].set_ylabel("heading error $e_\\psi$ [deg]")
    n_max, n_min = 103.931, -101.737
    for ax, side in ((axs[2], "left"), (axs[3], "right")):
        ax.axhline(n_max, color="black", ls="--", lw=0.8, alpha=0.6)
        ax.axhline(n_min, color="black", ls="--", lw=0.8, alpha=0.6)
        ax.axhline(0, color="black", lw=0.5, alpha=0.5)
        ax.set_ylabel(f"$n_{{{side}}}$ [rad/s]")
        ax.set_ylim(n_min * 1.12, n_max * 1.12)
    if varying:
        axs[4].set_ylabel("current $V_c$ [m/s]")
        axs[4].set_ylim(bottom=0)
        axs[5].set_ylabel("current towards $\\beta_c$ [deg]")
    axs[-1].set_xlabel("time [s]")
    axs[-1].set_xlim(0, max(tmax, 1e-3))
    title = title_for(run, group, eps_all)
    if len(eps) < len(eps_all):
        title += f" ({len(eps)} of {len(eps_all)} episodes shown)"
    axs[0].set_title(title)
    if per_ep:
        axs[0].legend(loc="center right", ncol=min(len(eps), 5), framealpha=0.9, handlelength=1.2)
    else:
        axs[0].legend(handles=outcome_legend_handles(eps_all), loc="center right", framealpha=0.9)
    fig.align_ylabels(axs)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def fig_thrusters(run, group, eps, path):
    # The middle start (e.g. episode 5 of table 7.2, as the thesis's figure 7.23).
    ordered = sorted(eps, key=lambda e: (int(e.get("start") or 0), int(e["episode"])))
    e = ordered[(len(ordered) - 1) // 2]
    t = run.traj(e)
    if t is None or len(t) < 2:
        return
    fig, ax = plt.subplots(figsize=(8.0, 3.4))
    ax.plot(t["t"][1:], t["n_left"][1:], color="#1f77b4", lw=0.9, label="$n_{left}$")
    ax.plot(t["t"][1:], t["n_right"][1:], color="#ff7f0e", lw=0.9, label="$n_{right}$", alpha=0.85)
    for v in (103.931, -101.737):
        ax.axhline(v, color="black", ls="--", lw=0.8, alpha=0.6)
    ax.set_ylim(-101.737 * 1.15, 103.931 * 1.15)
    ax.set_xlim(0, float(t["t"][-1]))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("propeller command [rad/s]")
    ax.set_title(f"{run.summary.get('suite', '')} {group}, {episode_label(e)} ({OUTCOME_LABELS.get(e['outcome'], e['outcome'])}): "
                 f"mean |dn/dt| = {to_float(e['mean_abs_dn_dt']):.0f} rad/s², "
                 f"saturated {100 * to_float(e['saturated_fraction']):.0f} % of steps\n{run.policy_label()}")
    ax.legend(loc="upper right", ncol=2, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def current_grid(run):
    speeds = sorted({to_float(e["current_speed"]) for e in run.episodes})
    dirs = sorted({to_float(e["current_dir_deg"]) for e in run.episodes})
    return speeds, dirs


def fig_heatmap(run, path):
    speeds, dirs = current_grid(run)
    k = np.zeros((len(speeds), len(dirs)))
    n = np.zeros_like(k)
    for e in run.episodes:
        i = speeds.index(to_float(e["current_speed"]))
        j = dirs.index(to_float(e["current_dir_deg"]))
        n[i, j] += 1
        k[i, j] += e["outcome"] == "docked"
    rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
    fig, ax = plt.subplots(figsize=(6.6, 5.0))
    im = ax.imshow(rate, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    for i in range(len(speeds)):
        for j in range(len(dirs)):
            if n[i, j] > 0:
                ax.text(j, i, f"{int(k[i, j])}/{int(n[i, j])}", ha="center", va="center", fontsize=9,
                        color="black" if 0.2 < rate[i, j] < 0.88 else "white")
    ax.set_xticks(range(len(dirs)), [f"{d:g}°" for d in dirs])
    ax.set_yticks(range(len(speeds)), [f"{v:.1f}" for v in speeds])
    ax.set_xlabel("current direction $\\beta_c$ (flows towards; 180° = onto the dock)")
    ax.set_ylabel("current speed $V_c$ [m/s]")
    ax.grid(False)
    s = run.summary
    lo, hi = s["success_wilson95"]
    ax.set_title(f"{s.get('suite', '')}: success {s['outcomes']['docked']}/{s['episodes']} = "
                 f"{100 * s['success_rate']:.0f} % (95 % CI {100 * lo:.0f}-{100 * hi:.0f} %)\n{run.policy_label()}")
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
    cb.set_label("success rate")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def fig_ned_grid(run, path):
    speeds, dirs = current_grid(run)
    fig, axs = plt.subplots(len(speeds), len(dirs), figsize=(2.0 * len(dirs) + 0.6, 2.3 * len(speeds) + 0.8),
                            sharex=True, sharey=True, squeeze=False)
    for i, v in enumerate(reversed(speeds)):
        for j, b in enumerate(dirs):
            ax = axs[i, j]
            eps = [e for e in run.episodes if to_float(e["current_speed"]) == v and to_float(e["current_dir_deg"]) == b]
            draw_scene(ax, run.world, (v, b), compact=True)
            for e in eps:
                t = run.traj(e)
                if t is None:
                    continue
                c = OUTCOME_COLOURS.get(e["outcome"], "grey")
                ax.plot(t["y"], t["x"], color=c, lw=0.7, alpha=0.85)
            draw_collisions(ax, eps, ms=7)
            k = sum(e["outcome"] == "docked" for e in eps)
            ax.set_title(f"{v:.1f} m/s, {b:g}°: {k}/{len(eps)}", fontsize=8)
            ax.tick_params(labelsize=7)
            if i == len(speeds) - 1:
                ax.set_xlabel("East y [m]", fontsize=8)
            if j == 0:
                ax.set_ylabel("North x [m]", fontsize=8)
    fig.suptitle(f"{run.summary.get('suite', '')}: NED paths per current ($V_c$, $\\beta_c$), {run.policy_label()}",
                 fontsize=11)
    handles = outcome_legend_handles(run.episodes)
    if any(collided(e) for e in run.episodes):
        handles.append(collision_handle(run.episodes))
    fig.legend(handles=handles, loc="upper right", ncol=4, fontsize=8,
               bbox_to_anchor=(0.99, 0.995))
    fig.tight_layout(rect=(0, 0, 1, 0.975))
    fig.savefig(path)
    plt.close(fig)


def fig_starts(run, path):
    eps = run.episodes
    cur = {(to_float(e["current_speed"]), to_float(e["current_dir_deg"])) for e in eps}
    with_current = len(cur) > 1
    ncols = 2 if with_current else 1
    fig, axs = plt.subplots(1, ncols, figsize=(6.0 * ncols, 6.6), squeeze=False)
    ax = axs[0, 0]
    draw_scene(ax, run.world)
    for o, c in OUTCOME_COLOURS.items():
        sel = [e for e in eps if e["outcome"] == o]
        if sel:
            ax.scatter([to_float(e["y0"]) for e in sel], [to_float(e["x0"]) for e in sel], s=9, color=c,
                       label=f"{OUTCOME_LABELS[o]} ({len(sel)})", alpha=0.8, zorder=5, lw=0)
    ax.set_xlabel("East $y_0$ [m]")
    ax.set_ylabel("North $x_0$ [m]")
    ax.set_title("start positions by outcome")
    ax.legend(loc="lower right", framealpha=0.9)
    if with_current:
        ax = axs[0, 1]
        for o, c in OUTCOME_COLOURS.items():
            sel = [e for e in eps if e["outcome"] == o]
            if sel:
                ax.scatter([to_float(e["current_dir_deg"]) for e in sel], [to_float(e["current_speed"]) for e in sel],
                           s=9, color=c, label=OUTCOME_LABELS[o], alpha=0.8, lw=0)
        ax.set_xlabel("current direction $\\beta_c$ [deg]")
        ax.set_ylabel("current speed $V_c$ [m/s]")
        ax.set_title("currents by outcome")
    s = run.summary
    lo, hi = s["success_wilson95"]
    fig.suptitle(f"{s.get('suite', '')}: {s['outcomes']['docked']}/{s['episodes']} docked "
                 f"({100 * s['success_rate']:.1f} %, 95 % CI {100 * lo:.1f}-{100 * hi:.1f} %), {run.policy_label()}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# Bits of the trajectories' faults column (DockingEnv::fault_flags()) and how they are drawn.
FAULT_KINDS = (  # bit, label, colour, drawn as a span (else a tick)
    (0, "GNSS dropout", "#1f77b4", True),
    (2, "frozen heading", "#ff7f0e", True),
    (3, "DVL dropout", "#9467bd", True),
    (1, "position outlier", "#d62728", False),
)
MAX_FAULT_EPISODES = 6


def fault_flags(t):
    if t is None or "faults" not in (t.dtype.names or ()):
        return None
    return np.array(t["faults"], dtype=np.int64)


def fault_spans(times, on):
    """(start, end) times of the runs of True in `on` (a step's faults hold until the next row)."""
    spans, start = [], None
    dt = float(times[1] - times[0]) if len(times) > 1 else 0.0
    for k, v in enumerate(on):
        if v and start is None:
            start = float(times[k])
        if not v and start is not None:
            spans.append((start, float(times[k])))
            start = None
    if start is not None:
        spans.append((start, float(times[-1]) + dt))
    return spans


def failures_first(items, limit):
    """Up to `limit` of the (episode, ...) tuples: at most limit // 2 failures, then docked ones,
    in episode order."""
    fail = [x for x in items if x[0]["outcome"] != "docked"]
    ok = [x for x in items if x[0]["outcome"] == "docked"]
    chosen = (fail[:limit // 2] + ok)[:limit]
    chosen.sort(key=lambda x: int(x[0]["episode"]))
    return chosen


def fig_faults(run, path):
    """The sensor faults on the time series of up to MAX_FAULT_EPISODES episodes (failures first)."""
    with_faults = []
    for e in run.episodes:
        t = run.traj(e)
        f = fault_flags(t)
        if f is not None and f.any():
            with_faults.append((e, t, f))
    if not with_faults:
        return False
    chosen = failures_first(with_faults, MAX_FAULT_EPISODES)
    fig, axs = plt.subplots(len(chosen), 1, figsize=(8.0, 1.9 * len(chosen) + 0.8), sharex=True, squeeze=False)
    axs = axs[:, 0]
    for ax, (e, t, f) in zip(axs, chosen):
        times = np.array(t["t"], dtype=float)
        for bit, label, colour, span in FAULT_KINDS:
            on = (f >> bit) & 1 == 1
            if span:
                for a, b in fault_spans(times, on):
                    ax.axvspan(a, b, color=colour, alpha=0.22, lw=0)
            elif on.any():
                for x in times[on]:
                    ax.axvline(x, color=colour, lw=0.9, alpha=0.8)
        ax.plot(times, t["e_d"], color="black", lw=1.1)
        ax.set_ylabel("$e_d$ [m]")
        ax2 = ax.twinx()
        ep, idx = break_wraps(t["e_psi_deg"])
        ax2.plot(np.insert(times, idx + 1, np.nan), ep, color="#2a9d3f", lw=0.9, alpha=0.9)
        ax2.set_ylabel("$e_\\psi$ [deg]", color="#2a9d3f")
        ax.set_title(f"{episode_label(e)}: {OUTCOME_LABELS.get(e['outcome'], e['outcome'])}", fontsize=9)
    axs[-1].set_xlabel("time [s]")
    handles = [Patch(color=c, alpha=0.35 if span else 0.9, label=l) for _, l, c, span in FAULT_KINDS]
    handles += [Line2D([0], [0], color="black", label="$e_d$ (true)"),
                Line2D([0], [0], color="#2a9d3f", label="$e_\\psi$ (true)")]
    fig.suptitle(f"{run.summary.get('suite', '')}: sensor faults ({len(chosen)} of {len(with_faults)} episodes with faults)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 1.1 / fig.get_figheight()))
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()), ncol=3,
               fontsize=8, framealpha=0.9)
    fig.savefig(path)
    plt.close(fig)
    return True


MAX_CURRENT_EPISODES = 6


def fig_current(run, path):
    """The true current of up to MAX_CURRENT_EPISODES episodes whose current varies (failures first)."""
    varying = []
    for e in run.episodes:
        t = run.traj(e)
        if current_varies(t):
            varying.append((e, t))
    if not varying:
        return False
    chosen = failures_first(varying, MAX_CURRENT_EPISODES)
    fig, axs = plt.subplots(len(chosen), 1, figsize=(8.0, 1.9 * len(chosen) + 0.8), sharex=True, squeeze=False)
    axs = axs[:, 0]
    for ax, (e, t) in zip(axs, chosen):
        times = np.array(t["t"], dtype=float)
        speed, direction = current_series(t)
        ax.plot(times, speed, color="black", lw=1.1)
        ax.axhline(to_float(e["current_speed"]), color="black", ls=":", lw=0.9, alpha=0.7)
        ax.set_ylabel("$V_c$ [m/s]")
        ax2 = ax.twinx()
        ax2.plot(times, direction, color="#1f77b4", lw=0.9, alpha=0.9)
        ax2.axhline(to_float(e["current_dir_deg"]), color="#1f77b4", ls=":", lw=0.9, alpha=0.7)
        ax2.set_ylabel("$\\beta_c$ [deg]", color="#1f77b4")
        ax.set_title(f"{episode_label(e)} (group {e['group']}): {OUTCOME_LABELS.get(e['outcome'], e['outcome'])}",
                     fontsize=9)
    axs[-1].set_xlabel("time [s]")
    handles = [Line2D([0], [0], color="black", label="speed $V_c$ (true)"),
               Line2D([0], [0], color="#1f77b4", label="direction $\\beta_c$ (true, towards)"),
               Line2D([0], [0], color="grey", ls=":", label="the episode's initial current")]
    axs[-1].set_xlim(0, max(float(t["t"][-1]) for _, t in chosen))
    h = fig.get_figheight()
    fig.suptitle(f"{run.summary.get('suite', '')}: the current during {len(chosen)} of {len(varying)} episodes "
                 f"with a varying current", fontsize=10, y=1 - 0.08 / h, va="top")
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / h))
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 1 - 0.32 / h), ncol=3,
               fontsize=8, framealpha=0.9)
    fig.savefig(path)
    plt.close(fig)
    return True


def safe(name):
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def main(argv):
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    run = Run(argv[1])
    out = os.path.join(argv[1], "plots")
    os.makedirs(out, exist_ok=True)
    made = []
    have_traj = os.path.isdir(os.path.join(argv[1], "trajectories"))
    if have_traj and len(run.groups) <= MAX_GROUP_FIGURES:
        for g in run.groups:
            eps = run.in_group(g)
            for fn, prefix in ((fig_ned, "ned"), (fig_timeseries, "timeseries"), (fig_thrusters, "thrusters")):
                p = os.path.join(out, f"{prefix}_{safe(g)}.png")
                fn(run, g, eps, p)
                made.append(p)
    speeds, dirs = current_grid(run)
    if len(speeds) >= 2 and len(dirs) >= 2 and len(run.groups) == len(speeds) * len(dirs) and len(run.groups) > 2:
        p = os.path.join(out, "success_heatmap.png")
        fig_heatmap(run, p)
        made.append(p)
        if have_traj:
            p = os.path.join(out, "ned_grid.png")
            fig_ned_grid(run, p)
            made.append(p)
    if have_traj:
        p = os.path.join(out, "faults_timeseries.png")
        if fig_faults(run, p):
            made.append(p)
        p = os.path.join(out, "current_timeseries.png")
        if fig_current(run, p):
            made.append(p)
    if len(run.episodes) > MAX_PER_EPISODE_COLOURS and len(run.groups) == 1:
        p = os.path.join(out, "starts.png")
        fig_starts(run, p)
        made.append(p)
    for p in made:
        if os.path.exists(p):
            print(f"plot_eval.py: wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
