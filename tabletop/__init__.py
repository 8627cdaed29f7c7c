"""The table top every package shares: the table frame's grid, the height map and the sweep
(:mod:`tabletop.heightmap`), depth images fused into a height map (:mod:`tabletop.sensing`) and the
error a world raises when it cannot go on (:mod:`tabletop.errors`).

The ground floor of the project: numpy only; ``planners``, ``hardware`` and ``sandsim`` import it, and
it imports none of them.
"""

from tabletop.errors import WorldError
from tabletop.heightmap import DEFAULT_SPATULA_WIDTH_M, EmptyHeightMapError, Grid, HeightMap, Sweep, keep_blade_inside
from tabletop.sensing import HeightMapFuser, depth_to_points, pinhole_intrinsics, transform_points

__all__ = [
    "Grid", "HeightMap", "Sweep", "EmptyHeightMapError", "DEFAULT_SPATULA_WIDTH_M", "keep_blade_inside",
    "HeightMapFuser", "depth_to_points", "transform_points", "pinhole_intrinsics",
    "WorldError",
]
