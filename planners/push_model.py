"""The paper's simple forward push model (Sec. III-E, Fig. 3), on height maps.

Every source cell whose centre ``X_i`` lies in the sweep patch ``P`` is predicted to end at the
sweep's end line. With ``keep_lateral=True`` (default) it keeps its lateral offset from the sweep
axis, so its predicted end is ``X_i + (L - s_i) n_fw`` with ``s_i = n_fw . (X_i - X_start)`` and ``L``
the sweep length, i.e. ``t_fw,i = (L - s_i) n_fw``; with ``keep_lateral=False`` it ends at ``X_end``.
Material is moved, never created or destroyed: the world's walls clip the predicted ends back
onto the grid.
"""

from __future__ import annotations

import numpy as np

from planners.heightmap import HeightMap, Sweep

__all__ = ["predicted_ends_m", "push"]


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
