"""Sweeps at the walls (issue 25): OURS's wall rule.

A rigid blade is kept ``clearance_m`` off the walls (:func:`~planners.heightmap.keep_blade_inside`, as
the simulator executes sweeps). A blade that starts beside a wall and leaves it at a small angle
opens a wedge between its side and the wall, and what it pushes spills sideways into it (on OURS's
gather-from-uniform episodes one such sweep put 3.7 % of the material into the outer cell ring at
once; benchmarks/headroom/). :func:`along_walls` runs such sweeps parallel to the wall instead
(``planner.along_walls_m``). The variants tried and not kept (scoring candidates where the tool runs
them, wall-hugging copies) are in benchmarks/headroom/variants.py.

They act on arrays of candidates ``starts (C, 2)``, ``ends (C, 2)`` in metres.
"""

from __future__ import annotations

import numpy as np

__all__ = ["footprint_gaps_m", "wall_gaps_m", "along_walls"]


def wall_gaps_m(points_m: np.ndarray, walls_m) -> np.ndarray:
    """``(N,)``: each point's distance (m) to the nearest wall of ``walls_m = (x0, x1, y0, y1)``."""
    x0, x1, y0, y1 = walls_m
    p = np.asarray(points_m)
    return np.minimum.reduce([p[:, 0] - x0, x1 - p[:, 0], p[:, 1] - y0, y1 - p[:, 1]])


def footprint_gaps_m(starts_m: np.ndarray, ends_m: np.ndarray, width_m: float, walls_m) -> np.ndarray:
    """``(C, 4)``: per candidate the smallest distance (m) between the blade's footprint at its start or
    end and each wall ``x0, x1, y0, y1``, the footprint being the blade's width across the sweep
    direction (its thickness ignored)."""
    d = ends_m - starts_m
    n = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    half = np.abs(n[:, ::-1]) * width_m / 2        # half extents of the blade (width along the normal)
    x0, x1, y0, y1 = walls_m
    pts = np.stack([starts_m, ends_m], axis=1)     # (C, 2, 2)
    lo = pts.min(axis=1) - half
    hi = pts.max(axis=1) + half
    return np.stack([lo[:, 0] - x0, x1 - hi[:, 0], lo[:, 1] - y0, y1 - hi[:, 1]], axis=1)


def along_walls(starts_m: np.ndarray, ends_m: np.ndarray, width_m: float, walls_m, snap_m: float,
                clearance_m: float, min_along: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """The candidates with every sweep that starts beside a wall and runs along it turned parallel to
    that wall, its side at ``clearance_m``: a blade that leaves a wall at an angle opens a wedge
    between its side and the wall, and what it pushes spills into it (module docstring).

    A candidate is turned when its start's footprint side lies within ``snap_m`` of a wall and its
    direction ``n`` runs along it (``|n . t| >= min_along``, ``t`` the wall's tangent): the start is
    moved to the clearance and the end given the start's coordinate across the wall. Returns new
    arrays; the others are unchanged."""
    s, e = np.array(starts_m, float), np.array(ends_m, float)
    if len(s) == 0 or snap_m <= 0:
        return s, e
    d = e - s
    n = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    x0, x1, y0, y1 = walls_m
    half = width_m / 2
    for axis, lo, hi in ((0, x0, x1), (1, y0, y1)):
        along = np.abs(n[:, 1 - axis]) >= min_along
        for wall, sign in ((lo, 1.0), (hi, -1.0)):
            gap = sign * (s[:, axis] - wall) - half
            pick = along & (gap <= snap_m)
            at = wall + sign * (half + clearance_m)
            s[pick, axis] = at
            e[pick, axis] = at
    return s, e
