"""The simulated scene: the workspace on a flat table, walls, the kinematic spatula, the camera.

Python API (see the README's simulator section)::

    from sandsim.world.sim import Scene
    scene = Scene("sand")                       # material by name; Taichi starts on first use
    scene.spawn(init, volume_m3=1e-3, rng=rng)  # particles after an InitialDistribution, settled
    scene.step(0.5)                             # advance 0.5 s
    x = scene.positions()                       # (N, 3) metres, table frame, rows in spawn order
    hm = scene.heightmap()                      # sensed 2 cm HeightMap (depth camera + fusion)
    info = scene.execute_sweep(sweep)           # lower, sweep, lift, settle
    info = scene.execute_tool_path(t_s, position_m, yaw_rad)   # any spatula path

The spatula is a box (``width_m`` across the sweep, ``thickness_m`` along it, ``height_m`` tall)
whose blade stands vertical and perpendicular to its yaw direction; a pose is the centre of its
bottom edge ``(x, y, z)`` and the yaw of the sweep direction.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planners.heightmap import DEFAULT_SPATULA_WIDTH_M, Grid, HeightMap, Sweep, keep_blade_inside
from sandsim.world.sim.camera import DepthCamera
from sandsim.world.sim.materials import Material, load_material
from sandsim.world.sim.solver import GranularSolver, SimulationError, SolverParams
from sandsim.world.sim.spawn import lattice_capacity, spawn_from_profile

__all__ = ["Scene", "SpatulaParams", "SimulationError", "sweep_tool_path", "check_resolution", "min_resolution_m",
           "MIN_CELL_DIAMETERS", "MIN_CELL_PIXELS"]


@dataclass
class SpatulaParams:
    """The kinematic spatula and how a sweep drives it.

    Attributes:
        thickness_m: blade thickness along the sweep (m).
        height_m: blade height (m).
        speed_mps: speed along the sweep (m/s).
        vertical_speed_mps: lowering and lifting speed (m/s).
        clearance_m: gap between the lowered blade's bottom edge and the table (m).
        approach_m: the blade is lowered this far behind the sweep start and lifted this far
            past its end, along the sweep direction (0: exactly at the start and the end).
        lift_height_m: the blade travels this high above the tallest grain (m).
        settle_s: at most this long to let the material come to rest after a sweep (s).
        wall_clearance_m: the closest the blade's footprint comes to a wall beside or behind it (m;
            :func:`~planners.heightmap.keep_blade_inside`); ``None``: two particle diameters (the
            clearance before issue 25). 2 mm, less than a grain: a grain against the wall is carried
            along, not squeezed, and no gap is left for a heap's side to spill into
            (``python -m sandsim.validate``, the wall checks).
        wall_face_clearance_m: the clearance toward a wall the blade's face drives at (m); ``None``:
            two particle diameters, the layer a heap pushed into a wall needs (at 2 mm the solver
            squeezes grains out of the box).
    """

    thickness_m: float = 0.005
    height_m: float = 0.12
    speed_mps: float = 0.15
    vertical_speed_mps: float = 0.2
    clearance_m: float = 0.0005
    approach_m: float = 0.0
    lift_height_m: float = 0.01
    settle_s: float = 0.6
    wall_clearance_m: float | None = 0.002
    wall_face_clearance_m: float | None = None

    def validate(self) -> None:
        for key in ("thickness_m", "height_m", "speed_mps", "vertical_speed_mps"):
            if not getattr(self, key) > 0:
                raise ValueError(f"backend.spatula.{key} must be positive, got {getattr(self, key)!r}")
        for key in ("clearance_m", "approach_m", "lift_height_m", "settle_s"):
            if getattr(self, key) < 0:
                raise ValueError(f"backend.spatula.{key} must be non-negative, got {getattr(self, key)!r}")
        for key in ("wall_clearance_m", "wall_face_clearance_m"):
            value = getattr(self, key)
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"backend.spatula.{key} must be null or non-negative metres, got {value!r}")


def sweep_tool_path(sweep: Sweep, spatula: SpatulaParams, top_z_m: float, walls_m=None, keep_off_m: float = 0.0,
                    face_keep_off_m: float | None = None):
    """The spatula path of a straight sweep: lower at the start (the blade's bottom edge to
    ``clearance_m + sweep.blade_height_m`` above the table), move to the end at ``speed_mps``, lift.
    Returns ``(t_s (T,), position_m (T, 3), yaw_rad (T,))``.

    With ``walls_m = (x0, x1, y0, y1)`` the start and end are moved inside the walls so that the
    whole blade footprint (``spatula.thickness_m`` along the sweep, ``sweep.width_m`` across,
    at the sweep's yaw) keeps ``keep_off_m`` from every wall: a blade driven into a wall, or run
    along one with its side beyond it, would crush the grains in between; ``face_keep_off_m``
    (``None``: the same) is kept instead toward a wall the blade's face drives at
    (:func:`~planners.heightmap.keep_blade_inside`).
    """
    d = sweep.direction
    yaw = math.atan2(d[1], d[0])
    s = np.array(sweep.start_m, float) - spatula.approach_m * d
    e = np.array(sweep.end_m, float) + spatula.approach_m * d
    if walls_m is not None:
        s, e = keep_blade_inside(s, e, sweep.width_m, walls_m, keep_off_m, spatula.thickness_m, yaw, face_keep_off_m)
    z_lo = spatula.clearance_m + sweep.blade_height_m   # a grading sweep holds the blade above the table
    z_hi = max(top_z_m + spatula.lift_height_m, z_lo + 0.01)
    t_down = (z_hi - z_lo) / spatula.vertical_speed_mps
    length = float(np.linalg.norm(e - s))
    t_move = length / spatula.speed_mps
    t = np.array([0.0, t_down, t_down + t_move, 2 * t_down + t_move])
    pos = np.array([[s[0], s[1], z_hi], [s[0], s[1], z_lo], [e[0], e[1], z_lo], [e[0], e[1], z_hi]])
    return t, pos, np.full(4, yaw)


#: A height-map cell must be at least this many particle diameters wide (a cell narrower than two
#: grains measures single grains, not a surface) ...
MIN_CELL_DIAMETERS = 2.0
#: ... and at least this many camera pixels at the table (a cell's height from fewer points is noise).
MIN_CELL_PIXELS = 2.0


def min_resolution_m(material: Material, camera: DepthCamera) -> float:
    """The finest ``workspace.resolution_m`` the simulator measures: ``max(MIN_CELL_DIAMETERS * 2 r,
    MIN_CELL_PIXELS * camera pixel at the table)`` (sand: 1 cm; the default camera over a 1 m table,
    3.75 mm pixels: 7.5 mm)."""
    return max(MIN_CELL_DIAMETERS * material.diameter_m, MIN_CELL_PIXELS * camera.pixel_m)


def check_resolution(grid: Grid, material: Material, camera: DepthCamera) -> None:
    """Raise ``ValueError`` (naming the settings) when the map's cells are finer than the particles and
    the camera resolve (:func:`min_resolution_m`) or the camera does not see the whole workspace."""
    res, finest = grid.resolution_m, min_resolution_m(material, camera)
    if res < finest - 1e-12:
        raise ValueError(
            f"workspace.resolution_m={res:g} is finer than the particles and the camera allow: a cell must span "
            f"{MIN_CELL_DIAMETERS:g} particle diameters of material {material.name!r} (radius_m={material.radius_m:g}: "
            f"{MIN_CELL_DIAMETERS * material.diameter_m:g} m) and {MIN_CELL_PIXELS:g} camera pixels at the table "
            f"({camera.pixel_m * 1e3:.2f} mm each, backend.camera.width_px={camera.shape[1]}: "
            f"{MIN_CELL_PIXELS * camera.pixel_m:.3g} m); the smallest allowed workspace.resolution_m is {finest:.3g}")
    x0, x1, y0, y1 = grid.extent_m
    half_x, half_y = camera.view_m / 2, camera.view_m * camera.shape[0] / camera.shape[1] / 2
    cx, cy = camera.centre_m
    if cx - half_x > x0 + 1e-9 or cx + half_x < x1 - 1e-9 or cy - half_y > y0 + 1e-9 or cy + half_y < y1 - 1e-9:
        raise ValueError(
            f"the camera sees [{cx - half_x:.3g}, {cx + half_x:.3g}] x [{cy - half_y:.3g}, {cy + half_y:.3g}] m of the "
            f"table, not the whole workspace [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m: leave backend.camera.view_m and "
            f"backend.camera.centre_m unset (the camera then covers 1.2 x the workspace) or widen the view")


class Scene:
    """A granular scene over the workspace ``grid`` (see the module docstring).

    Args:
        material: a :class:`Material` or its name under ``conf/material/``.
        grid: the observation grid (default: the 0.5 m x 0.5 m workspace at 2 cm).
        params: :class:`SolverParams`.
        spatula: :class:`SpatulaParams`.
        walls: workspace walls keep material on the table (else material is free to leave,
            and counts as lost volume once outside the grid).
        z_max_m: domain height; a particle above it (or non-finite) is a blow-up.
        camera: a :class:`DepthCamera` (default: 0.8 m above the centre, 320 x 320 px).
        camera_frames: depth frames fused per observation.
        arch: Taichi architecture.
        fuser: keyword arguments of :class:`tabletop.sensing.HeightMapFuser` (default: no outlier
            rejection, ``outlier_m=None``: a rendered image has no flying pixels, and a steep ridge
            rises more than the default 3 cm within one 2 cm cell, so its top would be rejected).
    """

    def __init__(self, material="sand", grid: Grid | None = None, params: SolverParams | None = None,
                 spatula: SpatulaParams | None = None, walls: bool = True, z_max_m: float = 0.6,
                 camera: DepthCamera | None = None, camera_frames: int = 1, arch: str = "cpu",
                 fuser: dict | None = None):
        self.material: Material = load_material(material)
        self.grid = grid or Grid.for_workspace()
        self.params = params or SolverParams()
        self.spatula = spatula or SpatulaParams()
        self.spatula.validate()
        x0, x1, y0, y1 = self.grid.extent_m
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        self.camera = camera or DepthCamera((cx, cy), view_m=1.2 * max(x1 - x0, y1 - y0))
        check_resolution(self.grid, self.material, self.camera)
        self.walls = bool(walls)
        self.z_max_m = float(z_max_m)
        self.solver = GranularSolver(self.material, self.params, (x0, x1, y0, y1, self.z_max_m), self.walls, arch)
        self.camera_frames = int(camera_frames)
        self.fuser_kwargs = {"outlier_m": None, **(fuser or {})}
        self._fuser = None
        self._built_capacity = 0
        self.tool_pose = None

    # ------------------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.solver.n

    @property
    def time_s(self) -> float:
        return self.solver.time_s

    def capacity_for(self, region_m=None) -> int:
        """How many particles fit into the scene at spawning (lattice up to ``z_max_m``)."""
        region = region_m or self.grid.extent_m
        return lattice_capacity(region, self.material.radius_m, self.z_max_m)

    def place_particles(self, positions_m: np.ndarray, velocities_mps=None) -> None:
        """Put particles at ``positions_m (N, 3)`` (metres, table frame); all awake."""
        pos = np.asarray(positions_m, float)
        if len(pos) > self._built_capacity:
            self.solver.build(len(pos))
            self._built_capacity = len(pos)
        self.solver.set_particles(pos, velocities_mps)

    def spawn(self, init, volume_m3: float, rng=None, settle: bool = True, max_settle_s: float = 4.0) -> int:
        """Lay out ``volume_m3`` of bulk material after ``init`` (an InitialDistribution) without
        overlaps and (by default) let it settle. Returns the particle count."""
        n = self.material.particles_for_volume(volume_m3)
        cap = self.capacity_for()
        if n > cap:
            raise ValueError(f"volume_m3={volume_m3:g} needs {n} particles of {self.material.radius_m * 1e3:.2f} mm radius, "
                             f"more than fit the {self.grid.extent_m} workspace up to z = {self.z_max_m} m ({cap})")
        if n < 1:
            raise ValueError(f"volume_m3={volume_m3:g} holds no particle of material {self.material.name!r}")
        self.place_particles(self.spawn_positions(init, n, rng))
        if settle:
            self.settle(max_settle_s)
        return n

    def spawn_positions(self, init, n: int, rng=None) -> np.ndarray:
        """The ``(n, 3)`` non-overlapping positions (m) :meth:`spawn` lays out after ``init``."""
        rng = rng if rng is not None else np.random.default_rng(0)
        x0, x1, y0, y1 = self.grid.extent_m
        return spawn_from_profile(init, n, self.material.radius_m, (x0, x1, y0, y1), rng, self.z_max_m)

    def state(self) -> dict:
        """The simulation's state (:meth:`GranularSolver.state`): restoring it with :meth:`restore`
        continues bit for bit."""
        return self.solver.state()

    def restore(self, state: dict) -> None:
        """Continue from a :meth:`state` of a scene with the same material, settings and workspace."""
        n = int(state["n"])
        if n > self._built_capacity:
            self.solver.build(n)
            self._built_capacity = n
        self.solver.restore(state)

    # ------------------------------------------------------------------------------------------
    def step(self, duration_s: float) -> dict:
        """Advance ``duration_s`` seconds (whole substeps); returns the last substep's info."""
        a = self.solver.advance(max(1, int(round(duration_s * self.params.substep_hz))))
        return {"max_speed_mps": a["last_max_speed_mps"], "awake": a["awake"]}

    #: the rest test of :meth:`settle` runs every this many seconds of simulated time
    REST_TEST_S = 0.05

    def settle(self, max_time_s: float = 4.0, speed_mps: float = 1e-3) -> dict:
        """Step until every particle sleeps or moves slower than ``speed_mps``, at most
        ``max_time_s``; the test is made every :attr:`REST_TEST_S` of simulated time. Returns
        ``{'settle_s', 'max_speed_mps', 'awake', 'settled'}``."""
        t0 = self.time_s
        dt = self.params.dt_s
        chunk = max(1, int(self.REST_TEST_S * self.params.substep_hz))
        chunks, t = 0, t0
        while t - t0 < max_time_s:  # the chunks that start within max_time_s (the solver's float clock)
            for _ in range(chunk):
                t += dt
            chunks += 1
        info = {"max_speed_mps": 0.0, "awake": self.n}
        if chunks:
            a = self.solver.advance(chunks * chunk, rest_every=chunk, rest_speed_mps=speed_mps)
            info = {"max_speed_mps": a["last_max_speed_mps"], "awake": a["awake"]}
        settled = info["awake"] == 0 or info["max_speed_mps"] < speed_mps
        return {"settle_s": self.time_s - t0, "max_speed_mps": info["max_speed_mps"], "awake": info["awake"],
                "settled": bool(settled)}

    def positions(self) -> np.ndarray:
        """Particle positions ``(N, 3)``, metres, table frame. Row ``i`` is always the ``i``-th
        particle placed or spawned (the solver re-sorts its own arrays by cell now and then), so
        two calls compare particle by particle."""
        return self.solver.positions().astype(float)

    def velocities(self) -> np.ndarray:
        """Particle velocities ``(N, 3)``, m/s, rows as in :meth:`positions`."""
        return self.solver.velocities().astype(float)

    def asleep(self) -> np.ndarray:
        """``(N,)`` booleans, true for a sleeping particle, rows as in :meth:`positions`."""
        return self.solver.asleep()

    def surface_heights(self, grid: Grid | None = None) -> np.ndarray:
        """Top-surface height per cell (m) straight from the particles (no camera)."""
        return self.solver.surface_heights(grid or self.grid)

    def depth_image(self) -> np.ndarray:
        """One depth image ``(H, W)`` (m) of the current scene from :attr:`camera`."""
        return self.camera.render(self.solver.x, self.n, self.material.radius_m)

    def heightmap(self) -> HeightMap:
        """The sensed height map on :attr:`grid`: ``camera_frames`` depth images, each turned into
        a table-frame point cloud and fused by :class:`tabletop.sensing.HeightMapFuser`."""
        from tabletop.sensing import HeightMapFuser

        if self._fuser is None:
            self._fuser = HeightMapFuser(self.grid, **{"z_max_m": self.z_max_m, **self.fuser_kwargs})
        self._fuser.reset()
        hm = None
        for _ in range(max(1, self.camera_frames)):
            hm = self._fuser.update(self.camera.points_table(self.depth_image()))
        return hm

    # ------------------------------------------------------------------------------------------
    def execute_tool_path(self, t_s, position_m, yaw_rad, settle: bool = True) -> dict:
        """Drive the spatula along a path and (by default) let the material settle after it.

        Args:
            t_s: ``(T,)`` increasing times (s) of the way points.
            position_m: ``(T, 3)`` the blade's bottom-edge centre (m, table frame) at those times.
            yaw_rad: ``(T,)`` the blade's yaw: the direction it pushes, from the x axis (rad).

        The pose is interpolated linearly (yaw unwrapped) at every substep, so any path (e.g.
        the forward kinematics of a robot's joint trajectory) can be replayed.

        Returns info: ``sim_s``, ``wall_s``, ``substeps``, ``max_speed_mps``, ``settle_s``,
        ``lost_volume_m3`` (bulk volume of particles outside the grid), ``n_particles``.
        """
        t = np.asarray(t_s, float).reshape(-1)
        pos = np.asarray(position_m, float)
        yaw = np.unwrap(np.asarray(yaw_rad, float).reshape(-1))
        if t.ndim != 1 or len(t) < 2 or pos.shape != (len(t), 3) or yaw.shape != t.shape:
            raise ValueError("execute_tool_path: need t_s (T,), position_m (T, 3), yaw_rad (T,) with T >= 2")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pos)) and np.all(np.isfinite(yaw))):
            raise ValueError("execute_tool_path: the path contains non-finite values")
        if np.any(np.diff(t) < 0):
            raise ValueError("execute_tool_path: t_s must be non-decreasing")
        sp = self.spatula
        dims = dict(half_thickness_m=sp.thickness_m / 2, half_width_m=self._width_m / 2, height_m=sp.height_m)
        wall0 = time.perf_counter()
        dt = self.params.dt_s
        steps = max(1, int(math.ceil((t[-1] - t[0]) / dt)))
        vmax = 0.0

        tt = np.minimum(t[0] + np.arange(1, steps + 1) * dt, t[-1])  # as pose(min(t0 + k dt, t_end)), k = 1..steps
        tt = np.concatenate([[t[0]], tt])
        poses = np.column_stack([np.interp(tt, t, pos[:, 0]), np.interp(tt, t, pos[:, 1]),
                                 np.interp(tt, t, pos[:, 2]), np.interp(tt, t, yaw)])
        try:
            self.solver.set_tool(tuple(poses[1]), tuple(poses[0]), **dims)
            self.tool_pose = tuple(float(c) for c in poses[-1])
            vmax = self.solver.advance(steps, tool=self.solver.tool_rows(poses, dims["half_width_m"]))["max_speed_mps"]
        finally:
            self.solver.set_tool(None)
            self.tool_pose = None
        out = {"sim_s": steps * dt, "substeps": steps, "max_speed_mps": vmax}
        if settle:
            s = self.settle(sp.settle_s)
            out.update(settle_s=s["settle_s"], settled=s["settled"], substeps=steps + int(round(s["settle_s"] / dt)))
        out["wall_s"] = time.perf_counter() - wall0
        out["lost_volume_m3"] = self.lost_volume_m3()
        out["n_particles"] = self.n
        return out

    _width_m = DEFAULT_SPATULA_WIDTH_M

    def execute_sweep(self, sweep: Sweep, settle: bool = True) -> dict:
        """Execute a planner's straight sweep with the spatula (built on :meth:`execute_tool_path`)."""
        if sweep.length_m <= 0:
            return {"sim_s": 0.0, "substeps": 0, "max_speed_mps": 0.0, "wall_s": 0.0,
                    "lost_volume_m3": self.lost_volume_m3(), "n_particles": self.n}
        top = 0.0
        if self.n:
            top = float(self.solver.positions(spawn_order=False)[:, 2].max() + self.material.radius_m)
        walls = self.grid.extent_m if self.walls else None
        t, pos, yaw = sweep_tool_path(sweep, self.spatula, top, walls, keep_off_m=self.wall_clearance_m,
                                      face_keep_off_m=self.wall_face_clearance_m)
        self._width_m = sweep.width_m
        try:
            return self.execute_tool_path(t, pos, yaw, settle)
        finally:
            self._width_m = DEFAULT_SPATULA_WIDTH_M

    @property
    def wall_clearance_m(self) -> float:
        """The closest the blade's footprint comes to a wall beside or behind it, m
        (``spatula.wall_clearance_m``; ``None``: two particle diameters)."""
        c = self.spatula.wall_clearance_m
        return 2 * self.material.diameter_m if c is None else float(c)

    @property
    def wall_face_clearance_m(self) -> float:
        """The closest the blade's face comes to a wall it drives at, m (``spatula.wall_face_clearance_m``,
        by default two particle diameters)."""
        c = self.spatula.wall_face_clearance_m
        return 2 * self.material.diameter_m if c is None else float(c)

    def lost_volume_m3(self) -> float:
        """Bulk volume (m^3) of the particles outside the grid's rectangle."""
        if self.n == 0:
            return 0.0
        x = self.solver.positions(spawn_order=False)  # a count: the order does not matter
        out = ~self.grid.contains(x[:, :2])
        return float(out.sum() * self.material.particle_volume_m3 / self.material.packing_fraction)

    def max_overlap_m(self) -> float:
        return self.solver.max_overlap_m()[0]
