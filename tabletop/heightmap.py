"""The gridded height map and the sweep: the value types every sandsim package shares.

Conventions (used everywhere in sandsim):

* The table frame has its origin at the workspace's lower-left corner, x and y in metres in the
  table plane, z up (against gravity).
* A :class:`Grid` of ``shape = (nx, ny)`` cells of size ``resolution_m`` starts at ``origin_m``;
  cell ``(i, j)`` covers ``[x0 + i*res, x0 + (i+1)*res) x [y0 + j*res, y0 + (j+1)*res)`` and its
  centre is ``X_ij = origin + (i + 1/2, j + 1/2) * res`` (the paper's ``X_i``).
* ``HeightMap.heights_m[i, j]`` is the mean material height ``h_i`` in metres of that cell
  (the paper's ``H = (h, X)``, Sec. III-B), so the material volume is ``sum(h) * res**2`` m^3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Grid", "HeightMap", "Sweep", "EmptyHeightMapError", "DEFAULT_SPATULA_WIDTH_M", "keep_blade_inside"]

#: Width of the paper's spatula (Sec. IV-A), metres.
DEFAULT_SPATULA_WIDTH_M = 0.07


class EmptyHeightMapError(ValueError):
    """A height map holds no material, so it cannot be normalised into a distribution."""


@dataclass(frozen=True)
class Grid:
    """A regular 2-D grid of ``shape = (nx, ny)`` cells of side ``resolution_m`` from ``origin_m``."""

    shape: tuple[int, int]
    resolution_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        shape = tuple(int(s) for s in self.shape)
        if len(shape) != 2 or min(shape) < 1:
            raise ValueError(f"Grid.shape must be two positive cell counts, got {self.shape!r}")
        res = float(self.resolution_m)
        if not np.isfinite(res) or res <= 0:
            raise ValueError(f"Grid.resolution_m must be a positive number of metres, got {self.resolution_m!r}")
        origin = tuple(float(o) for o in self.origin_m)
        if len(origin) != 2 or not np.all(np.isfinite(origin)):
            raise ValueError(f"Grid.origin_m must be two finite coordinates in metres, got {self.origin_m!r}")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "resolution_m", res)
        object.__setattr__(self, "origin_m", origin)

    @classmethod
    def for_workspace(cls, size_m=(0.5, 0.5), resolution_m: float = 0.02, origin_m=(0.0, 0.0)) -> "Grid":
        """The grid covering a ``size_m`` rectangle with cells of ``resolution_m`` (sizes must divide)."""
        size = np.asarray(size_m, dtype=float)
        if size.shape != (2,) or np.any(~np.isfinite(size)) or np.any(size <= 0):
            raise ValueError(f"workspace size_m must be two positive lengths in metres, got {size_m!r}")
        if not np.isfinite(resolution_m) or resolution_m <= 0:
            raise ValueError(f"resolution_m must be a positive number of metres, got {resolution_m!r}")
        n = size / resolution_m
        if np.any(np.abs(n - np.round(n)) > 1e-6):
            raise ValueError(f"workspace size_m={tuple(size)} is not a whole number of {resolution_m} m cells")
        return cls((int(round(n[0])), int(round(n[1]))), resolution_m, origin_m)

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def cell_area_m2(self) -> float:
        return self.resolution_m**2

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the grid, metres."""
        x0, y0 = self.origin_m
        return (x0, x0 + self.shape[0] * self.resolution_m, y0, y0 + self.shape[1] * self.resolution_m)

    def axes_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates along x (nx,) and y (ny,), metres."""
        x0, y0 = self.origin_m
        r = self.resolution_m
        return x0 + (np.arange(self.shape[0]) + 0.5) * r, y0 + (np.arange(self.shape[1]) + 0.5) * r

    def centres_m(self) -> np.ndarray:
        """Cell centres ``X_i`` as an ``(nx*ny, 2)`` array in C order (index ``i*ny + j``), metres."""
        xs, ys = self.axes_m()
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    def contains(self, points_m: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Boolean mask of points ``(..., 2)`` inside the grid's rectangle shrunk by ``margin_m``."""
        p = np.asarray(points_m, dtype=float)
        x_min, x_max, y_min, y_max = self.extent_m
        eps = 1e-9
        return (
            (p[..., 0] >= x_min + margin_m - eps)
            & (p[..., 0] <= x_max - margin_m + eps)
            & (p[..., 1] >= y_min + margin_m - eps)
            & (p[..., 1] <= y_max - margin_m + eps)
        )

    def cell_index(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices ``(i, j)`` of points ``(..., 2)``, clipped onto the grid."""
        p = np.asarray(points_m, dtype=float)
        i = np.floor((p[..., 0] - self.origin_m[0]) / self.resolution_m).astype(int)
        j = np.floor((p[..., 1] - self.origin_m[1]) / self.resolution_m).astype(int)
        return np.clip(i, 0, self.shape[0] - 1), np.clip(j, 0, self.shape[1] - 1)

    def zeros(self) -> "HeightMap":
        return HeightMap(np.zeros(self.shape), self)


@dataclass(frozen=True)
class HeightMap:
    """Material heights ``h`` (metres, shape ``grid.shape``) on a :class:`Grid` (the paper's ``H``).

    Heights must be finite and non-negative; the array is copied and made read-only.
    """

    heights_m: np.ndarray
    grid: Grid

    def __post_init__(self) -> None:
        h = np.array(self.heights_m, dtype=float, copy=True)
        if h.shape != self.grid.shape:
            raise ValueError(f"heights_m has shape {h.shape}, but the grid is {self.grid.shape}")
        if not np.all(np.isfinite(h)):
            raise ValueError("heights_m contains NaN or infinite values")
        if np.any(h < 0):
            raise ValueError(f"heights_m must be non-negative metres (minimum {h.min():.3g} m)")
        h.setflags(write=False)
        object.__setattr__(self, "heights_m", h)

    @classmethod
    def from_array(cls, heights_m, resolution_m: float, origin_m=(0.0, 0.0)) -> "HeightMap":
        h = np.asarray(heights_m, dtype=float)
        if h.ndim != 2:
            raise ValueError(f"heights_m must be a 2-D array, got {h.ndim} dimensions")
        return cls(h, Grid(h.shape, resolution_m, origin_m))

    @property
    def resolution_m(self) -> float:
        return self.grid.resolution_m

    @property
    def origin_m(self) -> tuple[float, float]:
        return self.grid.origin_m

    @property
    def shape(self) -> tuple[int, int]:
        return self.grid.shape

    def centres_m(self) -> np.ndarray:
        return self.grid.centres_m()

    @property
    def volume_m3(self) -> float:
        """Material volume ``sum_i h_i * res^2``, cubic metres."""
        return float(self.heights_m.sum() * self.grid.cell_area_m2)

    @property
    def is_empty(self) -> bool:
        return not self.heights_m.sum() > 0

    def normalised(self) -> np.ndarray:
        """The paper's ``h~ = h / sum_i h_i`` (flat, C order); raises :class:`EmptyHeightMapError`."""
        total = self.heights_m.sum()
        if not total > 0:
            raise EmptyHeightMapError("the height map holds no material (all heights are zero)")
        return (self.heights_m / total).ravel()

    def with_heights(self, heights_m) -> "HeightMap":
        return HeightMap(heights_m, self.grid)

    def scaled_to_volume(self, volume_m3: float) -> "HeightMap":
        if not np.isfinite(volume_m3) or volume_m3 <= 0:
            raise ValueError(f"volume_m3 must be a positive volume in m^3, got {volume_m3!r}")
        v = self.volume_m3
        if not v > 0:
            raise EmptyHeightMapError("cannot scale an empty height map to a volume")
        return HeightMap(self.heights_m * (volume_m3 / v), self.grid)

    def same_grid(self, other: "HeightMap") -> bool:
        return self.grid == other.grid


@dataclass(frozen=True)
class Sweep:
    """The paper's straight-line sweep primitive ``a(X_start, X_end; w_spatula)`` (Sec. III-E).

    The spatula's blade is vertical, ``width_m`` wide and perpendicular to the sweep; its centre
    moves in a straight line from ``start_m`` to ``end_m`` (table frame, metres). The swept patch
    ``P`` is the rectangle ``{X : 0 <= n.(X - X_start) <= |X_end - X_start|, |n_perp.(X - X_start)| <= w/2}``
    with ``n`` the unit sweep direction.

    ``blade_height_m`` raises the blade's lower edge this far above its usual contact with the table
    (0, the paper's sweep: the blade scrapes the patch clean). A raised blade grades: it cuts what
    stands above that height and leaves a layer of that height behind it (``+task=level`` sets it to
    the target plane, :meth:`sandsim.tasks.Level.blade_height_m`).
    """

    start_m: np.ndarray
    end_m: np.ndarray
    width_m: float = DEFAULT_SPATULA_WIDTH_M
    meta: dict = field(default_factory=dict, compare=False)
    blade_height_m: float = 0.0

    def __post_init__(self) -> None:
        s = np.array(self.start_m, dtype=float).reshape(-1)
        e = np.array(self.end_m, dtype=float).reshape(-1)
        if s.shape != (2,) or e.shape != (2,):
            raise ValueError("Sweep start_m and end_m must be 2-D points (x, y) in metres")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(e))):
            raise ValueError("Sweep start_m and end_m must be finite")
        if not np.isfinite(self.width_m) or self.width_m <= 0:
            raise ValueError(f"Sweep width_m must be a positive width in metres, got {self.width_m!r}")
        s.setflags(write=False)
        e.setflags(write=False)
        object.__setattr__(self, "start_m", s)
        object.__setattr__(self, "end_m", e)
        object.__setattr__(self, "width_m", float(self.width_m))
        if not (np.isfinite(self.blade_height_m) and self.blade_height_m >= 0):
            raise ValueError(f"Sweep blade_height_m must be a non-negative height in metres, got {self.blade_height_m!r}")
        object.__setattr__(self, "blade_height_m", float(self.blade_height_m))

    def __eq__(self, other) -> bool:
        """Same start, end, width and blade height (``meta`` is ignored)."""
        if not isinstance(other, Sweep):
            return NotImplemented
        return (bool(np.array_equal(self.start_m, other.start_m)) and bool(np.array_equal(self.end_m, other.end_m))
                and self.width_m == other.width_m and self.blade_height_m == other.blade_height_m)

    def __hash__(self) -> int:
        return hash((tuple(self.start_m), tuple(self.end_m), self.width_m, self.blade_height_m))

    def with_blade_height(self, blade_height_m: float) -> "Sweep":
        """The same sweep with the blade's lower edge ``blade_height_m`` above the table."""
        return Sweep(self.start_m, self.end_m, self.width_m, self.meta, blade_height_m)

    @property
    def vector_m(self) -> np.ndarray:
        """``t = X_end - X_start``, metres."""
        return self.end_m - self.start_m

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.vector_m))

    @property
    def direction(self) -> np.ndarray:
        """Unit sweep direction ``n_fw``; raises for a zero-length sweep."""
        n = self.length_m
        if n <= 0:
            raise ValueError("a zero-length sweep has no direction")
        return self.vector_m / n

    @property
    def normal(self) -> np.ndarray:
        """Unit vector in the table plane perpendicular to the sweep (``n_fw`` rotated by +90 deg)."""
        d = self.direction
        return np.array([-d[1], d[0]])

    def patch_coordinates(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Along-sweep ``s`` and lateral ``l`` coordinates (metres) of points ``(..., 2)``."""
        rel = np.asarray(points_m, dtype=float) - self.start_m
        return rel @ self.direction, rel @ self.normal

    def in_patch(self, points_m: np.ndarray) -> np.ndarray:
        """Indicator ``1_P(X)`` of the swept patch for points ``(..., 2)``."""
        s, lat = self.patch_coordinates(points_m)
        eps = 1e-9
        return (s >= -eps) & (s <= self.length_m + eps) & (np.abs(lat) <= self.width_m / 2 + eps)

    def to_dict(self) -> dict:
        return {
            "start_m": [float(v) for v in self.start_m],
            "end_m": [float(v) for v in self.end_m],
            "width_m": self.width_m,
            **({"blade_height_m": self.blade_height_m} if self.blade_height_m else {}),
        }


def keep_blade_inside(start_m, end_m, width_m: float, walls_m, keep_off_m: float = 0.0, thickness_m: float = 0.0,
                      yaw_rad: float | None = None, face_keep_off_m: float | None = None):
    """``(start, end)`` moved inside the walls ``walls_m = (x0, x1, y0, y1)`` (metres) so that the blade's
    footprint there keeps ``keep_off_m`` from every wall: each point is clamped coordinate-wise into
    ``[x0 + h_x, x1 - h_x] x [y0 + h_y, y1 - h_y]`` with the footprint's half extents
    ``h = (|cos psi| t/2 + |sin psi| w/2, |sin psi| t/2 + |cos psi| w/2) + keep_off_m`` at the sweep's yaw
    ``psi`` (``yaw_rad``, by default that of ``end - start``; ``t``: blade thickness along the sweep, ``w``:
    its width across). Where the walls are closer together than the footprint, the point goes to the
    middle. A sweep along a wall is thus moved away from it, and one near a corner may change direction.

    ``face_keep_off_m`` (``None``: ``keep_off_m``) is the clearance kept instead where the blade's face
    drives toward a wall: the wall each coordinate of the sweep direction ``n`` runs toward gets the
    margin ``keep_off_m + |n_k| (face_keep_off_m - keep_off_m)``, so a blade pushing a heap into a
    wall stops short of it by ``face_keep_off_m`` while one running along a wall, or starting with its
    back to one, keeps only ``keep_off_m``.

    The simulator executes every sweep this way
    (:func:`sandsim.world.sim.scene.sweep_tool_path`); the sweep model predicts it (:mod:`planners.sweep_model`)."""
    s, e = np.array(start_m, float), np.array(end_m, float)
    yaw = math.atan2(e[1] - s[1], e[0] - s[0]) if yaw_rad is None else yaw_rad
    c, sn = abs(math.cos(yaw)), abs(math.sin(yaw))
    half = np.array([c * thickness_m / 2 + sn * width_m / 2, sn * thickness_m / 2 + c * width_m / 2]) + keep_off_m
    lo = np.array([walls_m[0], walls_m[2]]) + half
    hi = np.array([walls_m[1], walls_m[3]]) - half
    if face_keep_off_m is not None and face_keep_off_m != keep_off_m:
        extra = np.array([c, sn]) * (face_keep_off_m - keep_off_m)   # toward the wall the face drives at
        n = np.array([math.cos(yaw), math.sin(yaw)])
        hi = np.where(n > 1e-12, hi - extra, hi)
        lo = np.where(n < -1e-12, lo + extra, lo)
    mid = (lo + hi) / 2
    lo, hi = np.minimum(lo, mid), np.maximum(hi, mid)  # a workspace narrower than the blade
    return np.clip(s, lo, hi), np.clip(e, lo, hi)
