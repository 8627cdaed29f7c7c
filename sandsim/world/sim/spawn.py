"""Particle placement without overlaps: columns on a staggered lattice filled to a height profile.

Particles sit on a square lattice of spacing ``s = 1.5 d`` whose odd layers are shifted by
``(s/2, s/2)`` and stacked ``1.0 d`` apart (nearest centres ``>= 1.458 d``), with a seeded jitter
of ``+-0.13 d`` per axis, so no two particles overlap (``1.458 d - 2 * 0.13 d * sqrt(3) > d``) and
the packing is disordered once it collapses (a dense lattice stood as a solid column by static
friction alone in a first test). Each column
gets a particle count proportional to the profile's height there; the loose lattice (solid fraction
0.23) compacts to the material's packing fraction when it settles.
"""

from __future__ import annotations

import numpy as np

from planners.heightmap import Grid

__all__ = ["LATTICE_SPACING_D", "LAYER_SPACING_D", "JITTER_D", "spawn_from_profile", "spawn_cylinder",
           "lattice_capacity", "spawn_top_m"]

LATTICE_SPACING_D = 1.5
LAYER_SPACING_D = 1.0
JITTER_D = 0.13


def _sites(x0, x1, y0, y1, r):
    d = 2 * r
    s = LATTICE_SPACING_D * d
    edge = r + JITTER_D * d + 1e-5
    nx = int(np.floor((x1 - x0 - 2 * edge - s / 2) / s)) + 1
    ny = int(np.floor((y1 - y0 - 2 * edge - s / 2) / s)) + 1
    if nx < 1 or ny < 1:
        raise ValueError("the region is too small for a single particle column")
    return Grid((nx, ny), s, (x0 + edge - s / 2, y0 + edge - s / 2)), s


def lattice_capacity(region_m, radius_m: float, z_max_m: float) -> int:
    """How many particles the spawning lattice holds in ``region_m = (x0, x1, y0, y1)`` up to
    ``z_max_m`` (the 'more particles than fit' check)."""
    grid, _ = _sites(*region_m, radius_m)
    layers = int(np.floor((z_max_m - 2 * radius_m) / (LAYER_SPACING_D * 2 * radius_m))) + 1
    return grid.n_cells * max(layers, 0)


def _columns(counts: np.ndarray, grid: Grid, r: float, rng, z0: float = 0.0) -> np.ndarray:
    d = 2 * r
    s = grid.resolution_m
    xs, ys = grid.axes_m()
    total = int(counts.sum())
    out = np.empty((total, 3))
    k = 0
    ii, jj = np.nonzero(counts)
    for i, j in zip(ii, jj):
        m = np.arange(counts[i, j])
        shift = (m % 2) * 0.5 * s
        out[k:k + len(m), 0] = xs[i] + shift
        out[k:k + len(m), 1] = ys[j] + shift
        out[k:k + len(m), 2] = z0 + r * (1 + JITTER_D * 2) + m * LAYER_SPACING_D * d
        k += len(m)
    out += rng.uniform(-JITTER_D * d, JITTER_D * d, out.shape)
    return out


def _round_counts(expected: np.ndarray, n: int) -> np.ndarray:
    """Integer counts summing to exactly ``n``, each within one of ``expected * n / sum`` (by
    rounding the cumulative sum)."""
    e = expected.ravel() * (n / expected.sum())
    c = np.floor(np.cumsum(e) + 0.5).astype(np.int64)
    return np.diff(np.concatenate([[0], c])).reshape(expected.shape)


def spawn_from_profile(init, n_particles: int, radius_m: float, region_m, rng, z_max_m: float = 1.0,
                       supersample: int = 4) -> np.ndarray:
    """``n_particles`` positions ``(N, 3)`` (m) laid out after ``init``'s profile (a
    :class:`sandsim.tasks.inits.InitialDistribution`) in ``region_m = (x0, x1, y0, y1)``.

    Raises ``ValueError`` when the columns would rise above ``z_max_m``.
    """
    grid, counts, top = _profile_columns(init, n_particles, radius_m, region_m, supersample)
    if top > z_max_m:
        raise ValueError(f"{n_particles} particles of radius {radius_m * 1e3:.2f} mm stacked after init={init.name} "
                         f"would reach {top:.2f} m, above the domain's {z_max_m:.2f} m: fewer particles, a smaller "
                         f"volume_m3 or larger particles")
    return _columns(counts, grid, radius_m, rng)


def _profile_columns(init, n_particles: int, radius_m: float, region_m, supersample: int = 4):
    """The spawning lattice, its per-column particle counts after ``init``'s profile, and the top of
    the tallest column (m): ``(grid, counts, top_m)``."""
    grid, _ = _sites(*region_m, radius_m)
    profile = init.heightmap(grid, 1.0, supersample).heights_m
    counts = _round_counts(profile, int(n_particles))
    top = (counts.max() - 1) * LAYER_SPACING_D * 2 * radius_m + 2 * radius_m
    return grid, counts, float(top)


def spawn_top_m(init, n_particles: int, radius_m: float, region_m, supersample: int = 4) -> float:
    """Height (m) of the tallest spawning column of ``n_particles`` after ``init`` in ``region_m``
    (the loose lattice, about 2.6 times the settled pile's height): the check before a run."""
    return _profile_columns(init, n_particles, radius_m, region_m, supersample)[2]


def spawn_cylinder(centre_m, radius_m: float, n_particles: int, particle_radius_m: float, rng,
                   region_m=None) -> np.ndarray:
    """``n_particles`` in a vertical cylinder of ``radius_m`` around ``centre_m`` (x, y), filled
    bottom-up layer by layer (no overlaps). Returns ``(N, 3)`` metres."""
    r = particle_radius_m
    cx, cy = centre_m
    R = radius_m - r - JITTER_D * 2 * r
    pad = radius_m + 4 * r
    grid, s = _sites(cx - pad, cx + pad, cy - pad, cy + pad, r)
    xs, ys = grid.axes_m()
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    ok_even = (gx - cx) ** 2 + (gy - cy) ** 2 <= R**2
    ok_odd = (gx + s / 2 - cx) ** 2 + (gy + s / 2 - cy) ** 2 <= R**2
    per2 = int(ok_even.sum() + ok_odd.sum())
    if per2 == 0:
        raise ValueError("the cylinder is too narrow for a particle")
    pts = []
    m = 0
    d = 2 * r
    while sum(len(p) for p in pts) < n_particles:
        ok = ok_even if m % 2 == 0 else ok_odd
        shift = (m % 2) * s / 2
        layer = np.stack([gx[ok] + shift, gy[ok] + shift, np.full(ok.sum(), r * (1 + 2 * JITTER_D) + m * LAYER_SPACING_D * d)], 1)
        pts.append(layer)
        m += 1
    out = np.concatenate(pts)[:n_particles]
    return out + rng.uniform(-JITTER_D * d, JITTER_D * d, out.shape)
