"""Sweeps at the walls: candidates moved where the tool runs them, and wall-hugging variants (issue 25).

A rigid blade is kept ``clearance_m`` off the walls (:func:`~planners.heightmap.keep_blade_inside`, as
the simulator and the robot execute sweeps). Two consequences for a planner on a walled workspace:

* **Score what is executed.** A candidate whose footprint would cross a wall is run moved inside;
  :func:`executed` applies the same move to the candidates before they are scored, so the planner
  ranks the sweeps the tool will make.
* **Leave no gap to spill into.** A blade running beside a wall with its side a few centimetres off
  it spills what it pushes sideways into that gap, and material there stays: no later sweep can put
  its blade between the wall and the grains (on OURS's gather-from-uniform episodes one such sweep
  put 3.7 % of the material into the outer cell ring at once; benchmarks/headroom/). For a candidate
  whose footprint's side comes within ``snap_m`` of a wall, :func:`wall_hugging` adds the same sweep
  moved sideways (along the wall's normal) until that side runs at ``clearance_m``: the gap is gone
  and what stood in it is carried. The planner's own score decides between the two.

Both act on arrays of candidates ``starts (C, 2)``, ``ends (C, 2)`` in metres.
"""

from __future__ import annotations

import numpy as np

from tabletop.heightmap import keep_blade_inside

__all__ = ["executed", "wall_hugging", "footprint_gaps_m"]


def executed(starts_m: np.ndarray, ends_m: np.ndarray, width_m: float, walls_m, clearance_m: float,
             face_clearance_m: float | None = None, thickness_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The candidates as the tool runs them: each ``(start, end)`` through
    :func:`~planners.heightmap.keep_blade_inside` with the walls ``walls_m = (x0, x1, y0, y1)``."""
    s_out, e_out = np.empty_like(starts_m, dtype=float), np.empty_like(ends_m, dtype=float)
    for k, (s, e) in enumerate(zip(starts_m, ends_m)):
        s_out[k], e_out[k] = keep_blade_inside(s, e, width_m, walls_m, clearance_m, thickness_m,
                                               face_keep_off_m=face_clearance_m)
    return s_out, e_out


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


def wall_hugging(starts_m: np.ndarray, ends_m: np.ndarray, width_m: float, walls_m, snap_m: float,
                 clearance_m: float, min_along: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Wall-hugging variants ``(starts (K, 2), ends (K, 2))`` of the candidates (module docstring).

    A candidate gets one for each wall that its footprint's side comes within ``(clearance_m,
    snap_m]`` of while it runs along that wall (``|n . t| >= min_along`` for the wall's tangent ``t``,
    so a sweep straight at a wall is not moved sideways): the candidate translated along the wall's
    normal until that side runs ``clearance_m`` from it. Variants that would then leave the walls'
    box on the other side are dropped (a workspace narrower than the move)."""
    if snap_m <= clearance_m or len(starts_m) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    gaps = footprint_gaps_m(starts_m, ends_m, width_m, walls_m)
    d = ends_m - starts_m
    n = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    out_s, out_e = [], []
    for w, (axis, sign) in enumerate(((0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0))):
        along = np.abs(n[:, 1 - axis])              # the wall's tangent is the other axis
        pick = (gaps[:, w] > clearance_m + 1e-9) & (gaps[:, w] <= snap_m) & (along >= min_along)
        if not pick.any():
            continue
        shift = np.zeros((int(pick.sum()), 2))
        shift[:, axis] = sign * (gaps[pick, w] - clearance_m)
        s, e = starts_m[pick] + shift, ends_m[pick] + shift
        other = footprint_gaps_m(s, e, width_m, walls_m)
        ok = np.all(other >= clearance_m - 1e-9, axis=1)
        out_s.append(s[ok])
        out_e.append(e[ok])
    if not out_s:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(out_s), np.concatenate(out_e)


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
