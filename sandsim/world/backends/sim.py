"""``backend=sim``: the Taichi PBD granular simulator (the default backend).

``reset`` spawns the initial distribution as particles (no overlaps) and lets them settle;
``observe`` renders the virtual depth camera and fuses its point cloud into the 2 cm height map
through :mod:`tabletop.sensing`; ``execute`` drives the spatula along the sweep. A simulation that
blows up raises :class:`sandsim.world.WorldError` (the episode keeps its metrics so far).
"""

from __future__ import annotations

import numpy as np

from planners.heightmap import Grid, HeightMap, Sweep
from sandsim.tasks.inits import InitialDistribution
from sandsim.world import World, WorldError

__all__ = ["SimWorld"]


def _plain(node) -> dict:
    if node is None:
        return {}
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(node, DictConfig):
            return OmegaConf.to_container(node, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    return dict(node)


class SimWorld(World):
    """Particles on a table, swept by a kinematic spatula (see :mod:`sandsim.world.sim`).

    Args:
        grid, volume_m3: as for every :class:`~sandsim.world.World`.
        material: a material name or mapping (``conf/material/<name>.yaml``).
        arch: Taichi architecture (``cpu``, ``cuda``, ``vulkan``, ``auto``).
        solver: :class:`~sandsim.world.sim.solver.SolverParams` fields.
        spatula: :class:`~sandsim.world.sim.scene.SpatulaParams` fields.
        camera: :class:`~sandsim.world.sim.camera.DepthCamera` fields plus ``frames`` (fused per observation).
        walls: workspace walls keep the material on the table.
        z_max_m: domain height (m).
        initial_settle_s: at most this long to settle the initial distribution (s).
        pile_cache: reuse a settled initial pile from :mod:`sandsim.world.sim.pile_cache` when the same
            one was settled before (bit-identical to settling it again); ``False``: always settle.
        pile_cache_dir: the cache's folder (``None``: ``$SANDSIM_CACHE_DIR/piles`` or
            ``~/.cache/sandsim/piles``).

    Every setting is checked here, before the episode runs.
    """

    name = "sim"

    def __init__(self, grid: Grid, volume_m3: float, material="sand", arch: str = "cpu", solver=None, spatula=None,
                 camera=None, walls: bool = True, z_max_m: float = 0.6, initial_settle_s: float = 4.0,
                 pile_cache: bool = True, pile_cache_dir=None, **_ignored):
        super().__init__(grid, volume_m3)
        from sandsim.world.sim.camera import DepthCamera
        from sandsim.world.sim.materials import load_material
        from sandsim.world.sim.runtime import ARCHS
        from sandsim.world.sim.scene import Scene, SpatulaParams
        from sandsim.world.sim.solver import SolverParams

        if arch not in ARCHS:
            raise ValueError(f"backend.arch={arch!r} is not a Taichi architecture; valid: {', '.join(ARCHS)}")
        self.material = load_material(material if material is not None else "sand")
        params = SolverParams(**_plain(solver))
        spat = SpatulaParams(**_plain(spatula))
        cam = _plain(camera)
        frames = int(cam.pop("frames", 1))
        x0, x1, y0, y1 = grid.extent_m
        cam.setdefault("centre_m", ((x0 + x1) / 2, (y0 + y1) / 2))
        cam.setdefault("view_m", 1.2 * max(x1 - x0, y1 - y0))
        self.scene = Scene(self.material, grid, params, spat, walls=walls, z_max_m=z_max_m,
                           camera=DepthCamera(**cam), camera_frames=frames, arch=arch)
        self.initial_settle_s = float(initial_settle_s)
        if not isinstance(pile_cache, bool):
            raise ValueError(f"backend.pile_cache={pile_cache!r} must be true or false")
        if pile_cache_dir is not None and not isinstance(pile_cache_dir, str):
            raise ValueError(f"backend.pile_cache_dir={pile_cache_dir!r} must be a folder path or null")
        from sandsim.world.sim.pile_cache import PileCache

        self.pile_cache = PileCache(pile_cache_dir) if pile_cache else None
        self.n_particles = self.material.particles_for_volume(self.volume_m3)
        if self.n_particles < 1:
            raise ValueError(f"volume_m3={self.volume_m3:g} holds no particle of material {self.material.name!r}")
        cap = self.scene.capacity_for()
        if self.n_particles > cap:
            raise ValueError(f"volume_m3={self.volume_m3:g} needs {self.n_particles} particles of material "
                             f"{self.material.name!r} (r = {self.material.radius_m * 1e3:.2f} mm), more than fit the "
                             f"workspace up to z_max_m={z_max_m} ({cap})")
        self._reset = False
        self.reset_info: dict = {}

    def check_initial(self, init: InitialDistribution) -> None:
        """Refuse, before the run, an initial distribution whose spawning columns rise above
        ``z_max_m`` (e.g. 5.5 litres as one 10 cm pile on a 1 m table)."""
        from sandsim.world.sim.spawn import spawn_top_m

        r = self.material.radius_m
        top = spawn_top_m(init, self.n_particles, r, self.grid.extent_m)
        if top > self.scene.z_max_m:
            widen = {"gaussian": "init.sigma_m", "uniform": None}.get(init.name, "init.pile_radius_m")
            raise ValueError(f"volume_m3={self.volume_m3:g} with init={init.name} spawns {self.n_particles} particles of "
                             f"material {self.material.name!r} (radius_m={r:g}) in columns up to {top:.2f} m, above "
                             f"backend.z_max_m={self.scene.z_max_m:g}: use a smaller volume_m3"
                             + (f" or wider piles ({widen})" if widen else ""))

    def reset(self, init: InitialDistribution) -> None:
        from sandsim.world.sim.solver import SimulationError

        rng = np.random.default_rng([int(init.seed), 99])
        scene = self.scene
        try:
            pos = scene.spawn_positions(init, self.n_particles, rng)
            cache, key, hit = self.pile_cache, None, None
            if cache is not None:
                from sandsim.world.sim.runtime import ensure_taichi

                key = cache.key(scene, pos, self.initial_settle_s, 1e-3, ensure_taichi(scene.solver.arch))
                hit = cache.load(key)
            if hit is not None:
                scene.restore(hit[0])
                self.reset_info = {**hit[1], "pile_cache": "hit"}
            else:
                scene.place_particles(pos)
                self.reset_info = scene.settle(self.initial_settle_s, speed_mps=1e-3)
                if cache is not None:
                    cache.store(key, scene.state(), self.reset_info)
                    self.reset_info = {**self.reset_info, "pile_cache": "stored"}
        except SimulationError as exc:
            raise WorldError(f"sim: {exc}") from None
        self._reset = True

    def observe(self) -> HeightMap:
        if not self._reset:
            raise RuntimeError("SimWorld.observe() before reset()")
        return self.scene.heightmap()

    def execute(self, sweep: Sweep) -> dict:
        from sandsim.world.sim.solver import SimulationError

        if not self._reset:
            raise RuntimeError("SimWorld.execute() before reset()")
        try:
            info = self.scene.execute_sweep(sweep)
        except SimulationError as exc:
            raise WorldError(f"sim: {exc}") from None
        return info

    def execute_tool_path(self, t_s, position_m, yaw_rad) -> dict:
        """Replay an arbitrary spatula path (e.g. the forward kinematics of a joint trajectory)."""
        from sandsim.world.sim.solver import SimulationError

        try:
            return self.scene.execute_tool_path(t_s, position_m, yaw_rad)
        except SimulationError as exc:
            raise WorldError(f"sim: {exc}") from None

    def particles_m(self, spawn_order: bool = True):
        if not self._reset:
            return None
        # the solver's own order skips reading and applying its permutation (and the float64 copy)
        return self.scene.positions() if spawn_order else self.scene.solver.positions(spawn_order=False)

    resumes_exactly = True

    def state(self) -> dict:
        """The solver's state (every particle array and counter), the camera's noise generator and
        the reset info: :meth:`restore` continues bit for bit."""
        if not self._reset:
            raise RuntimeError("SimWorld.state() before reset()")
        return {"scene": self.scene.state(), "camera_rng": self.scene.camera.rng.bit_generator.state,
                "reset_info": dict(self.reset_info)}

    def restore(self, state) -> None:
        if state is None:
            raise ValueError("SimWorld.restore: the simulator needs its saved state")
        self.scene.restore(state["scene"])
        self.scene.camera.rng.bit_generator.state = state["camera_rng"]
        self.reset_info = dict(state["reset_info"])
        self._reset = True

    def stats(self) -> dict:
        """The simulator's share of the episode's ``timing_s``: solver kernel launches and the wall
        time in them (s, launch overhead included), substeps, and whether the initial pile came
        from the pile cache."""
        solver = self.scene.solver
        return {"sim_launches": solver.launches, "sim_kernel_s": solver.kernel_s, "sim_substeps": solver.substeps,
                "pile_cache": self.reset_info.get("pile_cache", "off")}
