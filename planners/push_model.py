"""The paper's simple forward push model (Sec. III-E, Fig. 3), on height maps.

Every source cell whose centre ``X_i`` lies in the sweep patch ``P`` is predicted to end at the
sweep's end line. With ``keep_lateral=True`` (default) it keeps its lateral offset from the sweep
axis, so its predicted end is ``X_i + (L - s_i) n_fw`` with ``s_i = n_fw . (X_i - X_start)`` and ``L``
the sweep length, i.e. ``t_fw,i = (L - s_i) n_fw``; with ``keep_lateral=False`` it ends at ``X_end``.
Material is moved, never created or destroyed: the world's walls clip the predicted ends back
onto the grid.

A grading sweep (``sweep.blade_height_m = b > 0``, :attr:`planners.heightmap.Sweep.blade_height_m`)
cuts only what stands above ``b``: a patch cell of height ``h_i`` gives ``max(h_i - b, 0)`` to the load
and keeps ``min(h_i, b)``. The load travels along its lane (the patch cells of one lateral offset, in
the order the blade passes them) and fills every cell it passes that lies below the blade's edge up
to ``b``, as material slips under a grader's blade into the low spots; what is left lands at the end
line, as above. With ``b = 0`` nothing lies below the edge and this is the paper's model.
"""

from __future__ import annotations

import numpy as np

from tabletop.heightmap import HeightMap, Sweep

__all__ = ["predicted_ends_m", "push", "grade_with_rest"]


def predicted_ends_m(points_m: np.ndarray, sweep: Sweep, keep_lateral: bool = True) -> np.ndarray:
    """Predicted end positions (metres) of points ``(..., 2)`` assumed to lie in the patch."""
    p = np.asarray(points_m, dtype=float)
    if not keep_lateral:
        return np.broadcast_to(sweep.end_m, p.shape).copy()
    s, _ = sweep.patch_coordinates(p)
    return p + (sweep.length_m - s)[..., None] * sweep.direction


def push(heightmap: HeightMap, sweep: Sweep, keep_lateral: bool = True) -> HeightMap:
    """Apply one sweep to ``heightmap`` with the forward push model; volume is conserved exactly."""
    if sweep.length_m <= 0:
        return heightmap
    if sweep.blade_height_m > 0:
        return grade_with_rest(heightmap, sweep, keep_lateral)[0]
    grid = heightmap.grid
    xy = grid.centres_m()
    h = heightmap.heights_m.ravel().copy()
    moving = sweep.in_patch(xy) & (h > 0)
    if not moving.any():
        return heightmap
    ends = predicted_ends_m(xy[moving], sweep, keep_lateral)
    i, j = grid.cell_index(ends)
    dest = i * grid.shape[1] + j
    mass = h[moving]
    h[moving] = 0.0
    np.add.at(h, dest, mass)
    return HeightMap(h.reshape(grid.shape), grid)


def grade_with_rest(heightmap: HeightMap, sweep: Sweep, keep_lateral: bool = True) -> tuple[HeightMap, float]:
    """:func:`push` for a blade held ``sweep.blade_height_m`` above the table (module docstring):
    cut above the edge, fill below it lane by lane, the rest to the end line. Also returns the rest:
    the volume (m^3) the blade still carries at its end line."""
    grid = heightmap.grid
    b = sweep.blade_height_m
    xy = grid.centres_m()
    h = heightmap.heights_m.ravel().copy()
    cells = np.flatnonzero(sweep.in_patch(xy))
    if cells.size == 0:
        return heightmap, 0.0
    rest = 0.0
    s, lat = sweep.patch_coordinates(xy[cells])
    lane = np.rint(lat / grid.resolution_m).astype(np.int64)
    order = np.lexsort((s, lane))  # by lane, then along the sweep
    cells, lane, s = cells[order], lane[order], s[order]
    cut = np.maximum(h[cells] - b, 0.0)
    h[cells] -= cut
    ends = predicted_ends_m(xy[cells], sweep, keep_lateral)
    i, j = grid.cell_index(ends)
    dest = i * grid.shape[1] + j
    load: list[list] = []   # the lane's parcels [destination cell, volume], first cut first
    for k in range(cells.size):
        if cut[k] > 0:
            load.append([dest[k], cut[k]])
        c = cells[k]
        while load and h[c] < b:  # fill below the edge from the oldest parcels
            fill = min(load[0][1], b - h[c])
            h[c] += fill
            load[0][1] -= fill
            if load[0][1] <= 0:
                load.pop(0)
        if k + 1 == cells.size or lane[k + 1] != lane[k]:  # the lane's end: each parcel's rest to its end
            for d, v in load:
                h[d] += v
                rest += v
            load = []
    return HeightMap(h.reshape(grid.shape), grid), rest * grid.cell_area_m2
