"""Pointwise reachability of a cell layout, checked with an independent analytic IK.

    python -m hardware.reachability [--base 0.25 -0.16 -0.25] [--margin 0.1]

For every point of an ``n x n`` grid over the workspace, every tool height in ``--heights`` and
``--yaws`` blade yaws within pi/2 of the reference yaw (the yaws :func:`hardware.path.blade_yaw`
can choose), the vertical-blade tool pose is converted to the Franka Hand frame and solved by
panda-python's analytic IK (He & Liu, *Analytical inverse kinematics for Franka Emika Panda*,
ICARCV 2021: all four branches for a given joint-7 angle) over a sweep of joint-7 angles. A pose
counts as reachable when some solution keeps every joint ``margin`` rad inside the robot model's
limits. This says nothing about branch continuity along a path (the planner's tests do); it tells
whether a base pose can work at all. Needs panda-python (``pip install 'sandsim[franka]'``).
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from hardware.kinematics import ArmSetup, load_robot_model, pose_matrix
from hardware.path import down_pose

__all__ = ["reachable_fraction"]

#: panda-python's end-effector frame: the flange, then the Franka Hand's offset and rotation
T_FLANGE_HAND = pose_matrix((0.0, 0.0, 0.1034), (0.0, 0.0, -np.pi / 4))


def reachable_fraction(setup: ArmSetup, extent_m=(0.0, 0.5, 0.0, 0.5), heights_m=(0.0, 0.005, 0.06, 0.13),
                       n: int = 15, n_yaw: int = 9, margin_rad: float = 0.1, n_q7: int = 39):
    """Fraction of (point, height, yaw) poses with an IK solution inside the limits, and the list of
    unreachable ``(x, y, z, yaw - reference)``."""
    import panda_py

    m = setup.model
    T_home = setup.tool_pose(m.q_home_rad)
    ref = float(np.arctan2(T_home[1, 0], T_home[0, 0]))
    T_base_inv = np.linalg.inv(setup.T_table_base)
    T_tool_inv = np.linalg.inv(setup.T_flange_tool)
    x0, x1, y0, y1 = extent_m
    bad, total = [], 0
    for x, y, z, dyaw in itertools.product(np.linspace(x0, x1, n), np.linspace(y0, y1, n), heights_m,
                                           np.linspace(-np.pi / 2, np.pi / 2, n_yaw)):
        T_ee = T_base_inv @ down_pose([x, y, z], ref + dyaw) @ T_tool_inv @ T_FLANGE_HAND
        total += 1
        ok = False
        for q7 in np.linspace(m.q_min_rad[6] + margin_rad, m.q_max_rad[6] - margin_rad, n_q7):
            sols = panda_py.ik_full(T_ee, m.q_home_rad, q7)
            inside = np.all(np.isfinite(sols), axis=1) & np.all(sols >= m.q_min_rad + margin_rad, axis=1) \
                & np.all(sols <= m.q_max_rad - margin_rad, axis=1)
            if inside.any():
                ok = True
                break
        if not ok:
            bad.append((float(x), float(y), float(z), float(dyaw)))
    return 1.0 - len(bad) / total, bad


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", type=float, nargs=3, default=[0.25, -0.16, -0.25], help="base_xyz_m")
    ap.add_argument("--base-yaw", type=float, default=np.pi / 2, help="base yaw, rad")
    ap.add_argument("--tool", type=float, default=0.2, help="blade edge below the flange, m")
    ap.add_argument("--heights", type=float, nargs="+", default=[0.0, 0.005, 0.06, 0.13], help="tool heights, m")
    ap.add_argument("--margin", type=float, default=0.1, help="joint-limit margin, rad")
    ap.add_argument("--yaws", type=int, default=9)
    ap.add_argument("-n", type=int, default=15)
    args = ap.parse_args()
    for name in ("fer", "fr3"):
        setup = ArmSetup(load_robot_model(name), pose_matrix(args.base, (0, 0, args.base_yaw)),
                         pose_matrix((0, 0, args.tool), (0, 0, 0)))
        frac, bad = reachable_fraction(setup, heights_m=tuple(args.heights), n=args.n, n_yaw=args.yaws,
                                       margin_rad=args.margin)
        print(f"{name}: base {args.base} m, {100 * frac:.1f} % of poses reachable with {args.margin} rad margin"
              + (f"; unreachable e.g. {bad[:4]}" if bad else ""))


if __name__ == "__main__":
    main()
