"""Rasterising analytic 2-D shapes onto a :class:`~planners.heightmap.Grid`.

Every initial distribution and target is an analytic profile ``f(x, y) >= 0`` over the table plane.
It is integrated over each cell by ``k x k`` sub-sampling (midpoint rule), so a disk of radius
``R`` has the area ``pi R^2`` on any grid to within the sub-sampling error, and scaled so that the
height map holds a requested volume.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from tabletop.heightmap import Grid, HeightMap

Profile = Callable[[np.ndarray, np.ndarray], np.ndarray]


def rasterise(profile: Profile, grid: Grid, supersample: int = 8) -> np.ndarray:
    """Cell means of ``profile(x, y)`` over ``grid`` (shape ``grid.shape``), by midpoint sub-sampling."""
    k = int(supersample)
    nx, ny = grid.shape
    r = grid.resolution_m
    x0, y0 = grid.origin_m
    sub = (np.arange(k) + 0.5) / k
    xs = x0 + (np.arange(nx)[:, None] + sub[None, :]).ravel() * r
    ys = y0 + (np.arange(ny)[:, None] + sub[None, :]).ravel() * r
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    values = np.asarray(profile(gx, gy), dtype=float)
    return values.reshape(nx, k, ny, k).mean(axis=(1, 3))


def to_volume(values: np.ndarray, grid: Grid, volume_m3: float, what: str) -> HeightMap:
    """Scale non-negative cell values to a height map holding ``volume_m3`` cubic metres."""
    if not np.isfinite(volume_m3) or volume_m3 <= 0:
        raise ValueError(f"{what}: volume_m3 must be a positive volume in m^3, got {volume_m3!r}")
    total = float(values.sum())
    if not total > 0:
        raise ValueError(f"{what}: the shape covers no cell of the {grid.shape} grid")
    return HeightMap(values * (volume_m3 / (total * grid.cell_area_m2)), grid)


def disk(cx: float, cy: float, radius_m: float) -> Profile:
    """Indicator of the disk of ``radius_m`` around ``(cx, cy)``."""
    return lambda x, y: ((x - cx) ** 2 + (y - cy) ** 2 <= radius_m**2).astype(float)


def dome(cx: float, cy: float, radius_m: float) -> Profile:
    """Paraboloid pile ``1 - (d/R)^2`` for ``d < R`` around ``(cx, cy)``."""
    return lambda x, y: np.clip(1.0 - ((x - cx) ** 2 + (y - cy) ** 2) / radius_m**2, 0.0, None)


def gaussian(cx: float, cy: float, sigma_m: float) -> Profile:
    return lambda x, y: np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma_m**2))


def union(profiles: list[Profile]) -> Profile:
    """Sum of profiles (disjoint shapes) ."""
    return lambda x, y: sum(p(x, y) for p in profiles)


def sample_separated_centres(
    rng: np.random.Generator,
    n: int,
    radius_m: float,
    extent_m: tuple[float, float, float, float],
    margin_m: float,
    gap_m: float,
    what: str,
    max_tries: int = 10_000,
) -> np.ndarray:
    """``n`` centres of ``radius_m`` disks inside ``extent_m`` (shrunk by the radius and ``margin_m``)
    whose disks are at least ``gap_m`` apart, by seeded rejection sampling."""
    x_min, x_max, y_min, y_max = extent_m
    lo = np.array([x_min, y_min]) + radius_m + margin_m
    hi = np.array([x_max, y_max]) - radius_m - margin_m
    if np.any(hi < lo):
        raise ValueError(f"{what}: a disk of radius {radius_m} m does not fit in the workspace")
    centres: list[np.ndarray] = []
    for _ in range(max_tries):
        c = lo + rng.random(2) * (hi - lo)
        if all(np.linalg.norm(c - o) >= 2 * radius_m + gap_m for o in centres):
            centres.append(c)
            if len(centres) == n:
                return np.array(centres)
    raise ValueError(
        f"{what}: could not place {n} disks of radius {radius_m} m at least {gap_m} m apart in the "
        f"workspace; use a smaller radius"
    )
