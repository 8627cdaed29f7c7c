"""Depth images and point clouds to the height map, moved to :mod:`tabletop.sensing` (shared with the
hardware's cameras); re-exported here so that ``from sandsim.sensing import HeightMapFuser`` keeps working."""

from tabletop.sensing import HeightMapFuser, depth_to_points, pinhole_intrinsics, transform_points

__all__ = ["depth_to_points", "transform_points", "HeightMapFuser", "pinhole_intrinsics"]
