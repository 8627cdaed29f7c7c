"""The height map and the sweep, moved to :mod:`tabletop.heightmap` (the package below every other);
re-exported here so that ``from planners.heightmap import Sweep`` keeps working."""

from tabletop.heightmap import DEFAULT_SPATULA_WIDTH_M, EmptyHeightMapError, Grid, HeightMap, Sweep, keep_blade_inside

__all__ = ["Grid", "HeightMap", "Sweep", "EmptyHeightMapError", "DEFAULT_SPATULA_WIDTH_M", "keep_blade_inside"]
