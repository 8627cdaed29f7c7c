"""Shaping tasks: each makes a target height map on the observation's grid with its volume.

``+task=`` options (one YAML file each under ``conf/task/``):

* ``gather``: one disk at a seeded random centre (the paper's GATHER).
* ``sep2``, ``sep3``, ``sep4``: N equal, non-overlapping disks at seeded random centres (SEP-N).
* ``letter``: a capital letter (``task.letter=E``, A-Z) drawn with a built-in bitmap font.
* ``image``: a user's mask (``task.path=`` a PNG, or a ``.npy`` 2-D array); brighter/larger values
  mean more material, fitted into the workspace keeping its aspect ratio.
* ``level``: levelling / grading (issue 13): a plane over ``task.region_m`` (default the whole
  workspace) at the height that holds the observed volume, optionally inclined by ``task.slope_deg``
  rising towards ``task.direction_deg``.

The other tasks' targets are flat-topped where the shape is (equal height), zero elsewhere, and is scaled to the
current material's volume so OT compares like with like (Sec. III-B normalisation).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sandsim.tasks import font, shapes
from tabletop.heightmap import HeightMap

__all__ = ["Task", "Gather", "Separate", "Letter", "Image", "Level", "mask_profile", "nominal_centres"]


class Task:
    """A target-shape generator. ``seed`` fixes the target independently of the episode's seed."""

    name = "task"

    def __init__(self, name: str | None = None, seed: int | None = None, margin_m: float = 0.02,
                 default_sweeps: int | None = None):
        if name is not None:
            self.name = name
        if default_sweeps is not None and (not isinstance(default_sweeps, int) or default_sweeps < 0):
            raise ValueError(f"task.default_sweeps must be a non-negative integer, got {default_sweeps!r}")
        self.default_sweeps = default_sweeps
        if margin_m < 0:
            raise ValueError(f"task.margin_m must be non-negative metres, got {margin_m!r}")
        self.seed = seed
        self.margin_m = float(margin_m)

    def profile(self, extent_m, rng: np.random.Generator) -> shapes.Profile:  # pragma: no cover
        raise NotImplementedError

    def target(self, current: HeightMap, rng: np.random.Generator) -> HeightMap:
        """The target height map on ``current.grid`` holding ``current.volume_m3``."""
        if current.is_empty:
            raise ValueError(f"task={self.name}: the current height map holds no material to shape")
        return shapes.to_volume(self._shape(current.grid, rng), current.grid, current.volume_m3, f"task={self.name}")

    def check(self, grid, rng: np.random.Generator) -> None:
        """Raise ``ValueError`` when :meth:`target` with ``rng`` could not draw a shape on ``grid``
        (disks that do not fit, a shape outside every cell): the episode checks it before it runs."""
        if not self._shape(grid, rng).sum() > 0:
            raise ValueError(f"task={self.name}: the shape covers no cell of the {grid.shape} grid")

    def _shape(self, grid, rng: np.random.Generator) -> np.ndarray:
        if self.seed is not None:
            rng = np.random.default_rng([int(self.seed), 104729])
        return shapes.rasterise(self.profile(grid.extent_m, rng), grid)

    #: whether :meth:`blade_height_m` holds the blade at the target surface (a grading task)
    grades = False

    def blade_height_m(self, sweep, target: HeightMap) -> float:
        """The height of the blade's lower edge above the table for ``sweep`` towards ``target``
        (:attr:`planners.heightmap.Sweep.blade_height_m`): 0 for the shaping tasks (the paper's sweep
        scrapes the patch down to the table)."""
        return 0.0

    def grade(self, sweep, target: HeightMap):
        """``sweep`` with its blade at :meth:`blade_height_m` (the same object when that is its height)."""
        blade_m = self.blade_height_m(sweep, target)
        return sweep if blade_m == sweep.blade_height_m else sweep.with_blade_height(blade_m)

    def describe(self) -> dict:
        return {"task": self.name}


class Separate(Task):
    """``n`` equal disks of ``radius_m`` at least ``gap_m`` apart (``n = 1`` is GATHER).

    ``nominal=False`` (the paper's simulation study): the centres are drawn at random from the target
    seed. ``nominal=True`` (the paper's hardware experiments, Sec. V-E: "the respective nominal target
    shapes"): fixed, symmetric centres, see :func:`nominal_centres`."""

    def __init__(self, n: int = 2, radius_m: float = 0.06, gap_m: float = 0.04, nominal: bool = False,
                 **kw):
        super().__init__(**kw)
        if not isinstance(nominal, bool):
            raise ValueError(f"task.nominal must be true or false, got {nominal!r}")
        self.nominal = nominal
        if int(n) < 1:
            raise ValueError(f"task.n must be a positive number of disks, got {n!r}")
        if not radius_m > 0:
            raise ValueError(f"task.radius_m must be a positive radius in metres, got {radius_m!r}")
        if gap_m < 0:
            raise ValueError(f"task.gap_m must be non-negative metres, got {gap_m!r}")
        self.n, self.radius_m, self.gap_m = int(n), float(radius_m), float(gap_m)

    def profile(self, extent_m, rng):
        if self.nominal:
            centres = nominal_centres(self.n, self.radius_m, extent_m, self.margin_m, self.gap_m,
                                      f"task={self.name}")
        else:
            centres = shapes.sample_separated_centres(
                rng, self.n, self.radius_m, extent_m, self.margin_m, self.gap_m, f"task={self.name}")
        self.centres_m = centres
        return shapes.union([shapes.disk(*c, self.radius_m) for c in centres])

    def describe(self):
        return {"task": self.name, "n": self.n, "radius_m": self.radius_m, "nominal": self.nominal}


def nominal_centres(n: int, radius_m: float, extent_m, margin_m: float, gap_m: float, what: str) -> np.ndarray:
    """Fixed, symmetric disk centres (metres) for the nominal targets of the hardware experiments.

    With workspace centre ``c`` and ``q`` a quarter of its shorter side: ``n = 1`` the centre;
    ``n = 2`` at ``c +- (q, 0)``; ``n = 4`` at the quarter points ``c + (+-q, +-q)``; any other ``n``
    evenly on a circle of radius ``q`` about ``c``, the first at ``+y``. A layout whose disks leave
    the workspace (shrunk by ``margin_m``) or come closer than ``gap_m`` is refused."""
    x_min, x_max, y_min, y_max = extent_m
    c = np.array([(x_min + x_max) / 2, (y_min + y_max) / 2])
    q = min(x_max - x_min, y_max - y_min) / 4
    if n == 1:
        centres = c[None, :]
    elif n == 2:
        centres = np.array([c + (-q, 0.0), c + (q, 0.0)])
    elif n == 4:
        centres = np.array([c + (sx * q, sy * q) for sy in (-1, 1) for sx in (-1, 1)])
    else:
        a = np.pi / 2 + 2 * np.pi * np.arange(n) / n
        centres = c + q * np.stack([np.cos(a), np.sin(a)], axis=1)
    lo = np.array([x_min, y_min]) + radius_m + margin_m
    hi = np.array([x_max, y_max]) - radius_m - margin_m
    if np.any(centres < lo - 1e-12) or np.any(centres > hi + 1e-12):
        raise ValueError(f"{what}: the nominal layout of {n} disks of radius {radius_m} m does not fit in the "
                         f"workspace with task.margin_m={margin_m}; use a smaller task.radius_m")
    for i in range(n):
        for j in range(i):
            if np.linalg.norm(centres[i] - centres[j]) < 2 * radius_m + gap_m - 1e-12:
                raise ValueError(f"{what}: the nominal disks of radius {radius_m} m overlap or come closer "
                                 f"than task.gap_m={gap_m} m; use a smaller task.radius_m")
    return centres


class Gather(Separate):
    """One disk of ``radius_m`` at a seeded random centre."""

    name = "gather"

    def __init__(self, radius_m: float = 0.08, **kw):
        super().__init__(n=1, radius_m=radius_m, gap_m=0.0, **kw)


def mask_profile(mask: np.ndarray, extent_m, margin_m: float, size_m: float | None = None) -> shapes.Profile:
    """Profile of an image ``mask`` (rows top to bottom) fitted, centred and aspect-kept, into the
    workspace ``extent_m`` shrunk by ``margin_m``; ``size_m`` caps the longer side's length."""
    mask = np.asarray(mask, dtype=float)
    rows, cols = mask.shape
    x_min, x_max, y_min, y_max = extent_m
    avail_w = x_max - x_min - 2 * margin_m
    avail_h = y_max - y_min - 2 * margin_m
    if avail_w <= 0 or avail_h <= 0:
        raise ValueError("task.margin_m leaves no room in the workspace")
    px = min(avail_w / cols, avail_h / rows)
    if size_m is not None:
        px = min(px, size_m / max(rows, cols))
    left = (x_min + x_max) / 2 - cols * px / 2
    top = (y_min + y_max) / 2 + rows * px / 2

    def profile(x, y):
        c = np.floor((x - left) / px).astype(int)
        r = np.floor((top - y) / px).astype(int)
        ok = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
        out = np.zeros(np.shape(x))
        out[ok] = mask[r[ok], c[ok]]
        return out

    return profile


class Letter(Task):
    """A capital letter (A-Z), ``size_m`` tall, centred in the workspace (5 x 7 bitmap font)."""

    name = "letter"

    def __init__(self, letter: str = "E", size_m: float = 0.4, **kw):
        super().__init__(**kw)
        self.letter = str(letter).upper() if isinstance(letter, str) else letter
        self.glyph = font.glyph(letter)  # validates A-Z
        if not size_m > 0:
            raise ValueError(f"task.size_m must be a positive size in metres, got {size_m!r}")
        self.size_m = float(size_m)

    def profile(self, extent_m, rng):
        return mask_profile(self.glyph, extent_m, self.margin_m, self.size_m)

    def describe(self):
        return {"task": f"{self.name}_{self.letter}", "letter": self.letter}


class Image(Task):
    """A user-drawn target: ``path`` to a PNG (grey levels, dark = empty) or a ``.npy`` 2-D array."""

    name = "image"

    def __init__(self, path: str | None = None, invert: bool = False, **kw):
        super().__init__(**kw)
        self.path = path
        self.mask = load_mask(path, invert)

    def profile(self, extent_m, rng):
        return mask_profile(self.mask, extent_m, self.margin_m)

    def describe(self):
        return {"task": self.name, "path": str(self.path)}


def load_mask(path, invert: bool = False) -> np.ndarray:
    """Read a target mask in ``[0, 1]`` (rows top to bottom) from a PNG or ``.npy`` file."""
    if path is None or str(path) == "":
        raise ValueError("task=image needs task.path=<a .png image or a .npy 2-D array>")
    p = Path(str(path)).expanduser()
    if p.is_dir():
        raise ValueError(f"task.path={path}: is a folder (give a .png image or a .npy 2-D array)")
    if not p.is_file():
        raise ValueError(f"task.path={path}: no such file (give a .png image or a .npy 2-D array)")
    suffix = p.suffix.lower()
    if suffix not in (".npy", ".png"):
        raise ValueError(f"task.path={path}: unsupported file type {suffix!r}; valid: .png, .npy")
    try:
        if suffix == ".npy":
            arr = np.load(p, allow_pickle=False).astype(float)
        else:
            from PIL import Image as PILImage

            with PILImage.open(p) as im:
                if im.mode in ("RGBA", "LA"):
                    alpha = np.asarray(im.getchannel("A"), dtype=float) / 255.0
                    grey = np.asarray(im.convert("L"), dtype=float) / 255.0
                    arr = grey * alpha
                else:
                    arr = np.asarray(im.convert("L"), dtype=float) / 255.0
    except Exception as exc:  # unreadable, corrupt, pickled or non-numeric: never a traceback
        raise ValueError(f"task.path={path}: cannot read it as a {suffix} mask ({type(exc).__name__}: {exc})") from None
    if arr.ndim != 2 or min(arr.shape) < 1:
        raise ValueError(f"task.path={path}: expected a 2-D mask, got an array of shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"task.path={path}: the mask must hold finite, non-negative values")
    if arr.max() > 1:
        arr = arr / arr.max()
    if invert:
        arr = 1.0 - arr
    if not arr.sum() > 0:
        raise ValueError(f"task.path={path}: the mask is empty (no pixel marks material)")
    return arr


class Level(Task):
    """A plane over a rectangular region holding the current volume (levelling and grading).

    Cells whose centres lie in ``region_m = (x_min, x_max, y_min, y_max)`` (table frame, metres;
    ``None``: the whole workspace) get the height ``h0 + tan(slope_deg) * u`` with ``u`` the distance
    along ``direction_deg`` (from +x, counter-clockwise: the way the plane rises) from the region's
    centroid, so the linear part holds no volume and ``h0 = V / (N * cell area)`` for ``N`` cells;
    every other cell is zero. ``volume_m3`` (the config's ``volume_m3``) lets :meth:`check` refuse,
    before the run, a slope that drives the plane below the table.

    ``blade``: ``"grade"`` (default) holds every sweep's blade at the plane (:meth:`blade_height_m`),
    as a grader's blade is held at the grade; ``"table"`` sweeps as the shaping tasks do."""

    name = "level"
    BLADES = ("grade", "table")

    def __init__(self, region_m=None, slope_deg: float = 0.0, direction_deg: float = 0.0,
                 volume_m3: float | None = None, blade: str = "grade", **kw):
        super().__init__(**kw)
        if blade not in self.BLADES:
            raise ValueError(f"task.blade={blade!r} is not a blade setting; valid: {', '.join(self.BLADES)}")
        self.blade = blade
        self.grades = blade == "grade"
        if region_m is not None:
            try:
                region = tuple(float(v) for v in region_m)
            except (TypeError, ValueError):
                raise ValueError(f"task.region_m must be [x_min, x_max, y_min, y_max] in metres or null, "
                                 f"got {region_m!r}") from None
            if len(region) != 4 or not np.all(np.isfinite(region)) or not (region[0] < region[1] and region[2] < region[3]):
                raise ValueError(f"task.region_m must be [x_min, x_max, y_min, y_max] in metres with "
                                 f"x_min < x_max and y_min < y_max, got {region_m!r}")
            region_m = region
        try:
            slope, direction = float(slope_deg), float(direction_deg)
        except (TypeError, ValueError):
            raise ValueError(f"task.slope_deg and task.direction_deg must be numbers (degrees), "
                             f"got {slope_deg!r}, {direction_deg!r}") from None
        if not (np.isfinite(slope) and 0.0 <= slope < 90.0):
            raise ValueError(f"task.slope_deg must lie in [0, 90) degrees, got {slope_deg!r}")
        if not np.isfinite(direction):
            raise ValueError(f"task.direction_deg must be a finite angle in degrees, got {direction_deg!r}")
        if volume_m3 is not None and not (float(volume_m3) > 0 and np.isfinite(float(volume_m3))):
            raise ValueError(f"task.volume_m3 must be a positive volume in m^3, got {volume_m3!r}")
        self.region_m, self.slope_deg, self.direction_deg = region_m, slope, direction
        self.volume_m3 = None if volume_m3 is None else float(volume_m3)

    def _mask_and_rise(self, grid) -> tuple[np.ndarray, np.ndarray]:
        """The region's cells and ``tan(slope) * u`` on the grid (zero outside the region)."""
        x_min, x_max, y_min, y_max = grid.extent_m
        if self.region_m is not None:
            rx0, rx1, ry0, ry1 = self.region_m
            tol = 1e-9
            if rx0 < x_min - tol or rx1 > x_max + tol or ry0 < y_min - tol or ry1 > y_max + tol:
                raise ValueError(f"task.region_m={list(self.region_m)} leaves the workspace "
                                 f"[{x_min}, {x_max}] x [{y_min}, {y_max}] m")
        else:
            rx0, rx1, ry0, ry1 = x_min, x_max, y_min, y_max
        xs, ys = grid.axes_m()
        x, y = np.meshgrid(xs, ys, indexing="ij")
        mask = (x >= rx0 - 1e-12) & (x <= rx1 + 1e-12) & (y >= ry0 - 1e-12) & (y <= ry1 + 1e-12)
        if not mask.any():
            raise ValueError(f"task.region_m={list(self.region_m)} holds no cell centre of the "
                             f"{grid.resolution_m} m grid")
        d = np.deg2rad(self.direction_deg)
        u = (x - x[mask].mean()) * np.cos(d) + (y - y[mask].mean()) * np.sin(d)
        rise = np.where(mask, np.tan(np.deg2rad(self.slope_deg)) * u, 0.0)
        return mask, rise

    def plane(self, grid, volume_m3: float) -> np.ndarray:
        """The target heights (metres) on ``grid`` for ``volume_m3``; ``ValueError`` if they dip
        below the table."""
        mask, rise = self._mask_and_rise(grid)
        h0 = volume_m3 / (np.count_nonzero(mask) * grid.cell_area_m2)
        low = float(rise[mask].min())
        if h0 + low < -1e-12:  # low = tan(slope) * u_min < 0
            steepest = np.rad2deg(np.arctan(h0 * np.tan(np.deg2rad(self.slope_deg)) / -low))
            raise ValueError(f"task.slope_deg={self.slope_deg} drives the plane {1000 * -(h0 + low):.1f} mm below "
                             f"the table at its low edge (mean height {1000 * h0:.1f} mm for {volume_m3:g} m^3); "
                             f"this region and volume allow at most {steepest:.2f} deg")
        return np.where(mask, np.maximum(h0 + rise, 0.0), 0.0)

    def target(self, current: HeightMap, rng: np.random.Generator) -> HeightMap:
        if current.is_empty:
            raise ValueError(f"task={self.name}: the current height map holds no material to shape")
        return HeightMap(self.plane(current.grid, current.volume_m3), current.grid)

    def blade_height_m(self, sweep, target: HeightMap) -> float:
        """With ``blade="grade"``: ``min { h*(X_i) : X_i in P }``, the lowest target height over the
        cells whose centres lie in the sweep's patch ``P`` (0 when the patch leaves the region, whose
        outside is empty, or holds no cell centre). The blade then cuts only material above the plane
        and never digs below it; what it carries fills the cells below its edge as it passes (a
        horizontal blade on a sloped plane follows the lowest point it passes)."""
        if self.blade == "table" or sweep.length_m <= 0:
            return 0.0
        inside = sweep.in_patch(target.grid.centres_m())
        if not inside.any():
            return 0.0
        return float(target.heights_m.ravel()[inside].min())

    def check(self, grid, rng: np.random.Generator) -> None:
        if self.volume_m3 is None:
            self._mask_and_rise(grid)
        else:
            self.plane(grid, self.volume_m3)

    def describe(self):
        return {"task": self.name, "region_m": None if self.region_m is None else list(self.region_m),
                "slope_deg": self.slope_deg, "direction_deg": self.direction_deg, "blade": self.blade}
