#!/usr/bin/env python3
"""Which headings allow a berthing without collision in a given current (docs/training.md).

With the dock as a solid body (docking-task.md section 8), a contact is a berthing, not a
collision, only if at that moment the speed over ground is at most dock.u_max, the surge over
ground u is at least dock.u_min and abs(e_psi) <= dock.e_psi_max_deg. In steady straight motion the
Otter does not slide sideways through the water (v_r = 0: it has no lateral actuator and its sway
is damped in about T_sway = 1 s), so its velocity over ground is u_r h + V_c, with h the heading's
unit vector, u_r the surge through the water and V_c the current. Writing the current's parts
along and across the heading as a = V_c . h and c = V_c x h, the speed over ground is
sqrt(u^2 + c^2) with u = u_r + a. So a steady berthing at heading psi exists if and only if

    abs(c) = V_c abs(sin(beta_c - psi)) <= u_max,

with u in [u_min, sqrt(u_max^2 - c^2)], i.e. u_r in [u_min - a, sqrt(u_max^2 - c^2) - a]
(negative: the propellers brake in reverse). Within abs(e_psi) <= e_psi_max that leaves a window
of headings, printed here for each current: the heading must lie within asin(u_max / V_c) of the
current's line. Transient sway (turning just before contact) can widen it a little; thrust limits
do not narrow it for these currents (full reverse holds about 1.7 m/s through the water).

    python3 tools/berthing_window.py                    # thesis-7.2's currents and the training range's corners
    python3 tools/berthing_window.py --current 0.4 120  # one current: speed [m/s], direction it flows to [deg]
"""
import argparse
import math


def window(V, beta_deg, psi_d_deg=180.0, e_psi_max_deg=45.0, u_min=0.0, u_max=0.2, step_deg=0.05):
    """(e_psi_lo, e_psi_hi, u_r at the window's centre (lo, hi)) or None if no heading works."""
    ok = []
    n = int(round(2 * e_psi_max_deg / step_deg))
    for k in range(n + 1):
        e = -e_psi_max_deg + k * step_deg
        psi = math.radians(psi_d_deg + e)
        rel = math.radians(beta_deg) - psi
        a, c = V * math.cos(rel), V * math.sin(rel)
        if abs(c) <= u_max and math.sqrt(u_max * u_max - c * c) >= u_min:
            ok.append((e, u_min - a, math.sqrt(u_max * u_max - c * c) - a))
    if not ok:
        return None
    # The window is one interval: abs(sin) is unimodal over a 90-degree span of headings.
    mid = ok[len(ok) // 2]
    return ok[0][0], ok[-1][0], (mid[1], mid[2])


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--current", nargs=2, type=float, action="append", metavar=("SPEED", "DIR_DEG"),
                   help="current speed [m/s] and the direction it flows to [deg]; repeatable")
    p.add_argument("--u-max", type=float, default=0.2, help="dock.u_max [m/s] (default 0.2)")
    p.add_argument("--u-min", type=float, default=0.0, help="dock.u_min [m/s] (default 0)")
    p.add_argument("--e-psi-max", type=float, default=45.0, help="dock.e_psi_max_deg (default 45)")
    p.add_argument("--psi-d", type=float, default=180.0, help="world.psi_d_deg (default 180)")
    args = p.parse_args()
    currents = args.current or [(0.4, 180), (0.2, 140), (0.2, 220), (0.4, 120), (0.4, 240), (0.5, 180),
                                (0.5, 150), (0.5, 120), (0.5, 240)]
    print(f"Steady berthing without collision (speed over ground <= {args.u_max} m/s, u >= {args.u_min}, "
          f"abs(e_psi) <= {args.e_psi_max} deg):\n")
    print("| current (speed, direction) | e_psi window [deg] | width [deg] | surge through the water at its centre [m/s] |")
    print("|---|---|---:|---|")
    for V, b in currents:
        w = window(V, b, args.psi_d, args.e_psi_max, args.u_min, args.u_max)
        if w is None:
            print(f"| {V:g} m/s, {b:g} deg | none | 0 | - |")
        else:
            lo, hi, (ur_lo, ur_hi) = w
            print(f"| {V:g} m/s, {b:g} deg | {lo:+.1f} to {hi:+.1f} | {hi - lo:.1f} | {ur_lo:+.2f} to {ur_hi:+.2f} |")


if __name__ == "__main__":
    main()
