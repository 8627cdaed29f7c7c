"""An adaptive forward model of one sweep on a height map: carry, residue, side spill, avalanching.

The paper's push model (:mod:`planners.push_model`, Sec. III-E) moves every cell in the swept patch
``P`` to the sweep's end line. Real material leaves loose grains behind, leaks around the ends of a
blade as the load ahead of it grows, and a deposit steeper than the material's angle of repose
avalanches. :class:`SweepModel` predicts, for a sweep from ``X_start`` along ``n_fw`` over length
``L``, each patch cell ``i`` (height ``h_i``, along-sweep coordinate ``s_i``, lateral ``l_i``; cells
have equal areas, so heights stand for volumes):

* the blade runs where the robot puts it: with ``keep_off_m`` set, the sweep is first moved so that the
  blade's footprint keeps ``keep_off_m`` inside the grid's edges (its walls;
  :func:`~planners.heightmap.keep_blade_inside`, as the simulator executes sweeps), so a sweep planned
  along a wall runs beside it and the grains against the wall stay; ``None``: as planned;
* ``min(h_i, residue_m)`` stays in cell ``i`` (the loose grains a blade leaves on the table); in a
  cell on the grid's edge (against a wall) ``max(min(h_i, residue_m), wall_keep * h_i)`` stays;
* of the collected rest ``c_i = h_i - min(h_i, residue_m)``, the fraction
  ``exp(-spill_per_m * d_i)`` (``d_i = L - s_i``, the way left) reaches the end: it lands at
  ``X_i + d_i n_fw + ahead_m n_fw`` (the push model's prediction, moved ``ahead_m`` in front of the
  blade's face);
* the rest leaks sideways, half to each side, outside the blade (lateral offset
  ``+-(w/2 + res/2 + spill_out_m)``), where the exponential law puts it: at the distances
  ``x_q = -ln(1 - q (1 - e^{-k d_i})) / k`` past ``s_i`` (``k = spill_per_m``), ``q = 1/6, 1/2, 5/6``
  (:data:`SPILL_POINTS` pieces of equal mass); where that lies beyond a wall it lands in the wall's cell;
* with ``wedge``, the arriving load lands instead as the wedge a blade pushes: its back held by the
  blade's face, its top falling at ``repose_deg`` to a toe ``l`` ahead, so that its cross-section
  ``l^2 tan(repose) / 2`` holds the arriving volume ``V`` over the blade's width ``w``:
  ``l = sqrt(2 V / (w tan(repose)))``. Each cell's arrival is split into :data:`WEDGE_POINTS` equal
  pieces at the quantiles ``x_q = l (1 - sqrt(1 - q))`` of that triangle's mass, ``q = 1/6, 1/2, 5/6``.
  A toe beyond a wall piles in the wall's cell. Without it, the load lands at the end line and the
  avalanche spreads it back as far as forward, where the blade would hold it;
* then every slope steeper than ``repose_deg`` between 4-neighbour cells relaxes (explicit
  avalanche iterations, ``flux = max(0, h_i - h_j - tan(repose) dx) / 5``, mass conserving; walls
  are closed) until no step exceeds the angle by more than 0.1 mm.

With ``residue_m = spill_per_m = ahead_m = wall_keep = 0``, ``repose_deg = 90`` and ``keep_off_m = None`` it is
the push model.

It adapts online: :meth:`SweepModel.observe` adds, for each parameter set of a fixed grid, the misfit
``sum |h~_pred - h~_after|`` (L1 between the normalised predicted and observed maps, dimensionless,
in ``[0, 2]``) of the observed sweep, and :attr:`SweepModel.params` is the grid point with the lowest
misfit summed over the last ``memory`` observations (ties: the first in grid order), so the fit is
deterministic and costs one prediction per grid point per observation. Before any observation it
uses ``prior``. Only height maps are used: nothing about the material is known to it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, replace
from itertools import product

import numpy as np

from tabletop.heightmap import HeightMap, Sweep, keep_blade_inside

__all__ = ["SweepModelParams", "SweepModel", "relax", "DEFAULT_GRID", "WEDGE_GRID", "DEFAULT_PRIOR"]


@dataclass(frozen=True)
class SweepModelParams:
    """Parameters of :class:`SweepModel` (see the module docstring)."""

    residue_m: float = 0.0      # height of material each swept cell keeps (loose grains), metres
    spill_per_m: float = 0.0    # side-spill rate of the carried load, 1/m
    repose_deg: float = 90.0    # deposits steeper than this avalanche (90: never), degrees
    ahead_m: float = 0.0        # the deposit lands this far in front of the blade's end, metres
    spill_out_m: float = 0.01   # spill lands this much further out than just beside the blade, metres
    wall_keep: float = 0.0      # fraction of a wall cell's material the blade cannot reach (it keeps off walls)
    keep_off_m: float | None = None  # the blade's footprint is kept this far inside the walls (None: as planned), m
    wedge: bool = False         # the load arrives as a wedge ahead of the blade's face (see the module docstring)

    def __post_init__(self):
        if not (np.isfinite(self.residue_m) and self.residue_m >= 0):
            raise ValueError(f"sweep model residue_m must be non-negative metres, got {self.residue_m!r}")
        if not (np.isfinite(self.spill_per_m) and self.spill_per_m >= 0):
            raise ValueError(f"sweep model spill_per_m must be a non-negative rate in 1/m, got {self.spill_per_m!r}")
        if not 0.0 < self.repose_deg <= 90.0:
            raise ValueError(f"sweep model repose_deg must be in (0, 90] degrees, got {self.repose_deg!r}")
        if not (np.isfinite(self.ahead_m) and self.ahead_m >= 0):
            raise ValueError(f"sweep model ahead_m must be non-negative metres, got {self.ahead_m!r}")
        if not 0.0 <= self.wall_keep <= 1.0:
            raise ValueError(f"sweep model wall_keep must be a fraction in [0, 1], got {self.wall_keep!r}")
        if not (np.isfinite(self.spill_out_m) and self.spill_out_m >= 0):
            raise ValueError(f"sweep model spill_out_m must be non-negative metres, got {self.spill_out_m!r}")
        if self.keep_off_m is not None and not (np.isfinite(self.keep_off_m) and self.keep_off_m >= 0):
            raise ValueError(f"sweep model keep_off_m must be null or non-negative metres, got {self.keep_off_m!r}")
        if not isinstance(self.wedge, (bool, np.bool_)):
            raise ValueError(f"sweep model wedge must be true or false, got {self.wedge!r}")


#: the fitted parameter grid: the product of these values, one tuple per SweepModelParams field
DEFAULT_GRID = {
    "residue_m": (0.0, 0.0002, 0.0005, 0.001, 0.002),
    "spill_per_m": (0.0, 1.0, 2.5, 5.0, 10.0),
    "repose_deg": (20.0, 27.0, 33.0, 40.0, 50.0, 90.0),
    "ahead_m": (0.0, 0.02),
    "spill_out_m": (0.01,),     # fitted 0.01 (of 0, 0.01 and 0.02) on three of four sand episodes; fixed for cost
    "wall_keep": (0.0,),        # not needed once the blade is kept off the walls (keep_off_m)
    "keep_off_m": (None, 0.0125),   # as planned (the push model), or the footprint 1.25 cm inside the walls
    "wedge": (False,),          # WEDGE_GRID fits it
}
#: the grid with the arriving load as a wedge or at the end line, in place of ``ahead_m`` 0 / 0.02 m
#: (600 sets as well; LookaheadPlanner(heap="wedge"))
WEDGE_GRID = {**DEFAULT_GRID, "ahead_m": (0.0,), "wedge": (False, True)}
#: the side spill of each cell's load lands at this many points along the rest of its way
SPILL_POINTS = 3
#: a wedge-shaped arrival is placed at this many points ahead of the blade's face
WEDGE_POINTS = 3
#: before any observation: loose grains, some spill, a sand-like slope
DEFAULT_PRIOR = SweepModelParams(residue_m=0.0002, spill_per_m=1.0, repose_deg=33.0, ahead_m=0.0, keep_off_m=0.0125)


def relax(heights_m: np.ndarray, cell_m: float, repose_deg: float, tol_m: float = 1e-4,
          max_iter: int = 400) -> np.ndarray:
    """Avalanche ``heights_m`` (2-D, metres) until no 4-neighbour step exceeds ``tan(repose) * cell_m``
    by more than ``tol_m`` (or ``max_iter`` iterations); mass is conserved, nothing leaves the grid."""
    h = np.array(heights_m, dtype=float, copy=True)
    if repose_deg >= 90.0:
        return h
    limit = np.tan(np.radians(repose_deg)) * cell_m
    for _ in range(max_iter):
        dx = h[1:, :] - h[:-1, :]          # step from cell (i) to (i+1) along axis 0
        dy = h[:, 1:] - h[:, :-1]
        ex = np.maximum(np.abs(dx) - limit, 0.0)   # excess over the angle; |flux| = excess / 5
        ey = np.maximum(np.abs(dy) - limit, 0.0)
        # max |flux| * 5 with |flux| = excess / 5: the earlier test on the fluxes, bit for bit
        if max(ex.max(initial=0.0) / 5.0, ey.max(initial=0.0) / 5.0) * 5.0 <= tol_m:
            break
        fx = np.sign(dx) * ex / 5.0                # flux from the higher cell
        fy = np.sign(dy) * ey / 5.0
        h[1:, :] -= fx
        h[:-1, :] += fx
        h[:, 1:] -= fy
        h[:, :-1] += fy
    return h


class SweepModel:
    """Predicts the height map after a sweep and fits its parameters to observed sweeps.

    Args:
        prior: the parameters before any observation (:data:`DEFAULT_PRIOR`).
        adaptive: fit the parameters to what :meth:`observe` sees (``False``: always ``prior``).
        memory: how many of the latest observations the fit uses.
        grid: the candidate values of each parameter (:data:`DEFAULT_GRID`).
    """

    def __init__(self, prior: SweepModelParams | dict | None = None, adaptive: bool = True, memory: int = 20,
                 grid: dict | None = None):
        if isinstance(prior, dict):
            prior = SweepModelParams(**prior)
        self.prior = prior if prior is not None else DEFAULT_PRIOR
        if int(memory) < 1:
            raise ValueError(f"sweep model memory must be at least 1 observation, got {memory!r}")
        self.adaptive = bool(adaptive)
        self.memory = int(memory)
        grid = dict(DEFAULT_GRID if grid is None else grid)
        unknown = set(grid) - set(DEFAULT_GRID)
        if unknown:
            raise ValueError(f"sweep model grid: unknown parameters {sorted(unknown)}; valid: {sorted(DEFAULT_GRID)}")
        for k, v in DEFAULT_GRID.items():
            grid.setdefault(k, (getattr(self.prior, k),))
        self.grid = {k: tuple(x if x is None or isinstance(x, (bool, np.bool_)) else float(x) for x in grid[k])
                     for k in DEFAULT_GRID}
        self.candidates = [SweepModelParams(*vals) for vals in product(*self.grid.values())]
        self._losses: deque[np.ndarray] = deque(maxlen=self.memory)
        self.params = self.prior

    @property
    def n_observed(self) -> int:
        return len(self._losses)

    def predict(self, heightmap: HeightMap, sweep: Sweep, params: SweepModelParams | None = None) -> HeightMap:
        """The predicted map after ``sweep`` (volume conserved exactly)."""
        p = self.params if params is None else params
        geom = self._geometry(heightmap, sweep, p.keep_off_m)
        if geom is None:
            return heightmap
        return self._settle(geom, self._deposit(geom, p), p)

    @staticmethod
    def _geometry(heightmap: HeightMap, sweep: Sweep, keep_off_m: float | None = None) -> dict | None:
        """What a prediction needs that depends on no parameter but ``keep_off_m`` (``None``: nothing
        moves): the sweep as executed (:func:`~planners.heightmap.keep_blade_inside` with the grid's
        edges as walls, unless ``keep_off_m`` is ``None``) and the cells it moves."""
        grid = heightmap.grid
        if keep_off_m is not None and sweep.length_m > 0:
            a, b = keep_blade_inside(sweep.start_m, sweep.end_m, sweep.width_m, grid.extent_m, keep_off_m)
            sweep = Sweep(a, b, sweep.width_m)
        if sweep.length_m <= 0:
            return None
        xy = grid.centres_m()
        h = heightmap.heights_m.ravel()
        s, _ = sweep.patch_coordinates(xy)
        moving = sweep.in_patch(xy) & (h > 0)
        if not moving.any():
            return None
        i, j = np.divmod(np.flatnonzero(moving), grid.shape[1])
        return {"grid": grid, "h": h, "moving": moving, "m": h[moving], "xy": xy[moving], "s": s[moving],
                "dist": sweep.length_m - s[moving], "sweep": sweep,
                "wall": (i == 0) | (j == 0) | (i == grid.shape[0] - 1) | (j == grid.shape[1] - 1)}

    @staticmethod
    def _deposit(geom: dict, p: SweepModelParams) -> np.ndarray:
        """The flat map after the blade has moved the material, before any avalanche."""
        grid, sweep, moving, m, dist = geom["grid"], geom["sweep"], geom["moving"], geom["m"], geom["dist"]
        res = grid.resolution_m
        n, t = sweep.direction, sweep.normal
        h = geom["h"].copy()
        h[moving] = np.minimum(m, p.residue_m)
        if p.wall_keep > 0:
            h[moving] = np.where(geom["wall"], np.maximum(h[moving], p.wall_keep * m), h[moving])
        carried = m - h[moving]
        arrive = carried * np.exp(-p.spill_per_m * dist)
        spilled = carried - arrive
        ends = geom["xy"] + (dist + p.ahead_m)[:, None] * n
        if p.wedge and p.repose_deg < 90.0:
            # a wedge against the blade's face: cross-section A = V / w = l^2 tan(repose) / 2, its mass
            # density falling linearly to the toe at l; WEDGE_POINTS pieces at x_q = l (1 - sqrt(1 - q))
            length = np.sqrt(2.0 * arrive.sum() * res * res / sweep.width_m / np.tan(np.radians(p.repose_deg)))
            qs = (np.arange(WEDGE_POINTS) + 0.5) / WEDGE_POINTS
            dest = [ends + length * (1.0 - np.sqrt(1.0 - q)) * n for q in qs]
            mass = [arrive / WEDGE_POINTS] * WEDGE_POINTS
        else:
            dest, mass = [ends], [arrive]
        if p.spill_per_m > 0:
            # where the load spills: the exponential law truncated to the distance left, split into
            # SPILL_POINTS pieces of equal mass at their median quantiles x_q = -ln(1 - q (1 - e^{-k d})) / k
            side = sweep.width_m / 2 + res / 2 + p.spill_out_m
            lost = 1.0 - np.exp(-p.spill_per_m * dist)
            for q in (np.arange(SPILL_POINTS) + 0.5) / SPILL_POINTS:
                at = geom["s"] - np.log1p(-q * lost) / p.spill_per_m
                mid = sweep.start_m + at[:, None] * n
                dest += [mid + side * t, mid - side * t]
                mass += [0.5 * spilled / SPILL_POINTS, 0.5 * spilled / SPILL_POINTS]
        i, j = grid.cell_index(np.concatenate(dest))          # clipped onto the grid: walls keep it
        np.add.at(h, i * grid.shape[1] + j, np.concatenate(mass))
        return h

    @staticmethod
    def _settle(geom: dict, deposited: np.ndarray, p: SweepModelParams) -> HeightMap:
        grid = geom["grid"]
        out = relax(deposited.reshape(grid.shape), grid.resolution_m, p.repose_deg)
        return HeightMap(np.maximum(out, 0.0), grid)

    def misfits(self, before: HeightMap, sweep: Sweep, after: HeightMap) -> np.ndarray:
        """L1 misfit of the normalised prediction against ``after`` for every grid parameter set (the
        deposit before the avalanche is computed once for the parameter sets that differ only in
        ``repose_deg``)."""
        obs = after.normalised()
        unmoved = np.abs(before.normalised() - obs).sum()
        geoms = {k: self._geometry(before, sweep, k) for k in {c.keep_off_m for c in self.candidates}}
        deposits: dict[tuple, np.ndarray] = {}
        out = np.empty(len(self.candidates))
        for k, c in enumerate(self.candidates):
            geom = geoms[c.keep_off_m]
            if geom is None:
                out[k] = unmoved
                continue
            # every parameter but the one the avalanche uses (a wedge's length uses it too)
            key = c if c.wedge else replace(c, repose_deg=90.0)
            if key not in deposits:
                deposits[key] = self._deposit(geom, c)
            out[k] = np.abs(self._settle(geom, deposits[key], c).normalised() - obs).sum()
        return out

    def observe(self, before: HeightMap, sweep: Sweep, after: HeightMap) -> SweepModelParams:
        """Add one executed sweep and refit; returns the parameters now in use."""
        if not self.adaptive or before.is_empty or after.is_empty or sweep.length_m <= 0:
            return self.params
        self._losses.append(self.misfits(before, sweep, after))
        total = np.sum(self._losses, axis=0)
        self.params = self.candidates[int(np.argmin(total))]
        return self.params

    def reset(self) -> None:
        self._losses.clear()
        self.params = self.prior

    def describe(self) -> dict:
        return {"n_observed": self.n_observed, **asdict(self.params)}
