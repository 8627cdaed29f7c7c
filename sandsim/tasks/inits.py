"""Initial material distributions (``init=``): 1, 2 or 4 piles, a broad Gaussian, a uniform layer.

Each is an analytic profile over the table plane, seeded, and independent of any grid, so the
push-model world rasterises it onto the 2 cm height map and the simulator spawns particles from the
same profile on a fine grid (:meth:`InitialDistribution.heightmap` at any resolution).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sandsim.tasks import shapes
from tabletop.heightmap import Grid, HeightMap

__all__ = ["InitialDistribution", "INIT_NAMES", "DEFAULT_SWEEPS"]

#: The paper's sweep budgets (Sec. IV-D): 30 for the compact starts, 50 for the scattered ones.
DEFAULT_SWEEPS = {"blob1": 30, "blob2": 30, "gaussian": 30, "blob4": 50, "uniform": 50}
INIT_NAMES = tuple(DEFAULT_SWEEPS)


@dataclass
class InitialDistribution:
    """A seeded initial distribution of material over the workspace.

    Args:
        name: one of :data:`INIT_NAMES`.
        seed: random seed for the pile positions (the episode passes its own seed).
        workspace_m: ``(x_min, x_max, y_min, y_max)`` of the workspace, metres.
        pile_radius_m: radius of each paraboloid pile (blob inits), metres.
        sigma_m: standard deviation of the Gaussian init, metres.
        jitter_m: random displacement of pile centres from their nominal places, metres.
        margin_m: empty border kept along the workspace walls, metres.
        noise: relative amplitude of the seeded per-cell-scale ripple on the uniform layer.
    """

    name: str = "blob1"
    seed: int = 0
    workspace_m: tuple[float, float, float, float] = (0.0, 0.5, 0.0, 0.5)
    pile_radius_m: float = 0.1
    sigma_m: float = 0.08
    jitter_m: float = 0.04
    margin_m: float = 0.02
    noise: float = 0.1
    default_sweeps: int | None = None
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.name not in DEFAULT_SWEEPS:
            raise ValueError(f"init={self.name!r} is not an initial distribution; valid: {', '.join(INIT_NAMES)}")
        for key in ("pile_radius_m", "sigma_m"):
            if not getattr(self, key) > 0:
                raise ValueError(f"init.{key} must be positive metres, got {getattr(self, key)!r}")
        for key in ("jitter_m", "margin_m", "noise"):
            if getattr(self, key) < 0:
                raise ValueError(f"init.{key} must be non-negative, got {getattr(self, key)!r}")
        if self.default_sweeps is None:
            self.default_sweeps = DEFAULT_SWEEPS[self.name]

    def profile(self) -> shapes.Profile:
        """The seeded analytic profile ``f(x, y) >= 0`` (unnormalised)."""
        rng = np.random.default_rng([int(self.seed), 7919])
        x_min, x_max, y_min, y_max = self.workspace_m
        c = np.array([(x_min + x_max) / 2, (y_min + y_max) / 2])
        half = np.array([(x_max - x_min) / 2, (y_max - y_min) / 2])
        name = self.name
        if name == "uniform":
            inner = (x_min + self.margin_m, x_max - self.margin_m, y_min + self.margin_m, y_max - self.margin_m)
            phase = rng.random(4) * 2 * np.pi
            k = 2 * np.pi / 0.1

            def uniform(x, y):
                inside = (x >= inner[0]) & (x <= inner[1]) & (y >= inner[2]) & (y <= inner[3])
                ripple = 1 + self.noise * 0.5 * (np.sin(k * x + phase[0]) * np.sin(k * y + phase[1])
                                                 + np.sin(0.7 * k * x + phase[2] + 0.7 * k * y + phase[3]))
                return inside * ripple

            return uniform
        if name == "gaussian":
            centre = c + rng.uniform(-1, 1, 2) * self.jitter_m
            return self._clip(shapes.gaussian(*centre, self.sigma_m))
        n = {"blob1": 1, "blob2": 2, "blob4": 4}[name]
        r = self.pile_radius_m if n == 1 else self.pile_radius_m / np.sqrt(n) * 1.2
        if n == 1:
            nominal = [c]
        elif n == 2:
            angle = rng.uniform(0, np.pi)
            off = 0.5 * half.min() * np.array([np.cos(angle), np.sin(angle)])
            nominal = [c + off, c - off]
        else:
            nominal = [c + 0.5 * half * np.array(s) for s in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
        lo = np.array([x_min, y_min]) + r + self.margin_m
        hi = np.array([x_max, y_max]) - r - self.margin_m
        if np.any(hi < lo):
            raise ValueError(f"init={name}: piles of radius {r:.3f} m do not fit in the workspace")
        centres = [np.clip(p + rng.uniform(-1, 1, 2) * self.jitter_m, lo, hi) for p in nominal]
        return shapes.union([shapes.dome(*p, r) for p in centres])

    def _clip(self, profile: shapes.Profile) -> shapes.Profile:
        x_min, x_max, y_min, y_max = self.workspace_m
        m = self.margin_m

        def clipped(x, y):
            inside = (x >= x_min + m) & (x <= x_max - m) & (y >= y_min + m) & (y <= y_max - m)
            return profile(x, y) * inside

        return clipped

    def heightmap(self, grid: Grid, volume_m3: float, supersample: int = 8) -> HeightMap:
        """The distribution rasterised on ``grid`` and scaled to hold ``volume_m3`` cubic metres."""
        values = shapes.rasterise(self.profile(), grid, supersample)
        return shapes.to_volume(values, grid, volume_m3, f"init={self.name}")
