"""The simulator's building blocks: materials, configuration checks, spawning, free fall, the
spatula path, the depth camera through tabletop.sensing, blow-ups, and backend=sim end to end."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from scipy.spatial import cKDTree

from planners.heightmap import Grid, Sweep
from sandsim.experiment.episode import ConfigError, build, run
from sandsim.tasks.inits import InitialDistribution
from sandsim.world import WorldError

ROOT = Path(__file__).resolve().parent.parent
CONF = str(ROOT / "conf")


def _cfg(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="config", overrides=["backend=sim", "progress=false", *overrides])


# --- materials and configuration -------------------------------------------------------------


@pytest.mark.parametrize("name", ["sand", "gravel", "grit", "wood_chips"])
def test_material_files_document_themselves(name):
    from sandsim.world.sim import load_material

    m = load_material(name)
    assert m.name == name
    assert 0 < m.radius_m < 0.01 and m.density_kg_m3 > 0
    lo, hi = m.repose_deg
    assert 0 < lo < hi < 90 and m.repose_source
    text = (ROOT / "conf" / "material" / f"{name}.yaml").read_text()
    for key in ("radius_m", "density_kg_m3", "mu_static", "repose_deg", "repose_source"):
        assert key in text


def test_sand_is_the_default_material_and_dry_sand_range():
    from sandsim.world.sim import load_material

    cfg = _cfg("+task=gather")
    assert cfg.material.name == "sand"
    assert load_material("sand").repose_deg == (30.0, 35.0)


def test_unknown_material_rejected_with_options():
    from sandsim.world.sim import load_material

    with pytest.raises(ValueError, match="valid: .*gravel.*sand"):
        load_material("quicksand")
    r = subprocess.run([sys.executable, "-m", "sandsim", "+task=gather", "material=quicksand"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    assert "quicksand" in r.stderr and "sand" in r.stderr and "gravel" in r.stderr  # Hydra lists the options


def test_particles_larger_than_a_cell_rejected():
    cfg = _cfg("+task=gather", "workspace.resolution_m=0.004")
    with pytest.raises(ConfigError, match="workspace.resolution_m=0.004 is finer than the particles"):
        build(cfg)


def test_too_many_particles_rejected():
    cfg = _cfg("+task=gather", "volume_m3=0.2")
    with pytest.raises(ConfigError, match="more than fit"):
        build(cfg)


def test_time_step_too_large_rejected():
    cfg = _cfg("+task=gather", "backend.solver.substep_hz=100")
    with pytest.raises(ConfigError, match="time step .* too large .* substep_hz >= 400"):
        build(cfg)


def test_bad_arch_rejected():
    cfg = _cfg("+task=gather", "backend.arch=tpu")
    with pytest.raises(ConfigError, match="valid: cpu, cuda, vulkan, auto"):
        build(cfg)


def test_taichi_not_initialised_at_import():
    code = ("import sandsim.world.sim, sandsim.world.backends.sim, sandsim.world.sim.kernels, sandsim.world.sim.scene; "
            "from sandsim.world.sim.runtime import current_arch; import taichi as ti; "
            "assert current_arch() is None and not ti.lang.impl.get_runtime().prog, 'initialised'")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


# --- spawning, free fall, blow-ups -----------------------------------------------------------


@pytest.mark.parametrize("name", ["blob1", "blob4", "uniform", "gaussian"])
def test_spawn_without_overlap_and_count(name):
    from sandsim.world.sim.spawn import spawn_from_profile

    init = InitialDistribution(name, seed=2)
    pos = spawn_from_profile(init, 5000, 0.0025, (0, 0.5, 0, 0.5), np.random.default_rng(0))
    assert pos.shape == (5000, 3)
    nearest = cKDTree(pos).query(pos, 2)[0][:, 1]
    assert nearest.min() > 0.005  # no two centres closer than a diameter
    assert pos[:, 2].min() >= 0.0025 and pos[:, :2].min() > 0.0025 and pos[:, :2].max() < 0.4975


def test_free_fall_follows_gravity():
    from sandsim.validate import free_fall_check

    c = free_fall_check("sand", drop_m=0.2)
    assert c.passed, c.row()
    assert c.measured < 0.002


def test_blow_up_raises_world_error(grid):
    from sandsim.world.backends.sim import SimWorld

    world = SimWorld(grid, 2e-5)
    world.reset(InitialDistribution("blob1", seed=0))
    # a grain shot upwards at 50 m/s leaves the 0.6 m domain: a blow-up, not a silent loss
    x = world.scene.positions()
    v = np.zeros_like(x)
    v[0, 2] = 50.0
    world.scene.place_particles(x, v)
    with pytest.raises(WorldError, match="left the domain"):
        world.execute(Sweep(np.array([0.1, 0.1]), np.array([0.2, 0.1])))


# --- the spatula, the camera, backend=sim ----------------------------------------------------


@pytest.fixture(scope="module")
def small_pile():
    """A settled 0.2-litre pile in the middle of the workspace (shared by the tests below)."""
    from sandsim.world.sim import Scene

    scene = Scene("sand")
    scene.spawn(InitialDistribution("blob1", seed=1, pile_radius_m=0.06, jitter_m=0.0), 2e-4,
                np.random.default_rng(3))
    return scene


def test_sweep_path_lowers_moves_lifts():
    from sandsim.world.sim.scene import SpatulaParams, sweep_tool_path

    sp = SpatulaParams(speed_mps=0.2, vertical_speed_mps=0.5, clearance_m=0.001, lift_height_m=0.01)
    t, pos, yaw = sweep_tool_path(Sweep(np.array([0.1, 0.2]), np.array([0.3, 0.2])), sp, top_z_m=0.04)
    assert np.allclose(pos[0], [0.1, 0.2, 0.05]) and np.allclose(pos[1], [0.1, 0.2, 0.001])
    assert np.allclose(pos[2], [0.3, 0.2, 0.001]) and np.allclose(pos[3], [0.3, 0.2, 0.05])
    assert t[2] - t[1] == pytest.approx(0.2 / 0.2) and t[1] == pytest.approx(0.049 / 0.5)
    assert np.allclose(yaw, 0.0)


def test_sweep_path_keeps_the_whole_blade_inside_the_walls():
    from sandsim.world.sim.scene import SpatulaParams, sweep_tool_path

    sp = SpatulaParams(thickness_m=0.005)
    walls = (0.0, 0.5, 0.0, 0.5)
    # along the wall at y = 0.01: the 7 cm blade would reach 2.5 cm past it
    t, pos, yaw = sweep_tool_path(Sweep(np.array([0.0, 0.01]), np.array([0.5, 0.01]), 0.07), sp, 0.02, walls, 0.01)
    assert pos[1, 1] == pytest.approx(0.035 + 0.01) and pos[1, 0] == pytest.approx(0.0025 + 0.01)
    assert pos[2, 0] == pytest.approx(0.5 - 0.0025 - 0.01)
    # diagonal into a corner: every corner of the footprint stays 1 cm inside
    t, pos, yaw = sweep_tool_path(Sweep(np.array([0.3, 0.3]), np.array([0.5, 0.5]), 0.07), sp, 0.02, walls, 0.01)
    c, s = math.cos(yaw[0]), math.sin(yaw[0])
    for lx in (-0.0025, 0.0025):
        for ly in (-0.035, 0.035):
            corner = pos[2, :2] + [c * lx - s * ly, s * lx + c * ly]
            assert np.all(corner <= 0.49 + 1e-9) and np.all(corner >= 0.01 - 1e-9)


def test_tool_path_far_from_material_changes_nothing(small_pile):
    before = small_pile.positions()
    t = np.array([0.0, 0.3])
    pos = np.array([[0.05, 0.05, 0.001], [0.05, 0.45, 0.001]])  # along the empty left edge
    info = small_pile.execute_tool_path(t, pos, np.full(2, math.pi / 2))
    after = small_pile.positions()
    assert info["n_particles"] == len(before) == len(after)
    assert np.abs(np.sort(after, axis=0) - np.sort(before, axis=0)).max() < 1e-4


def test_camera_heightmap_matches_particle_surface(small_pile):
    hm = small_pile.heightmap()
    assert hm.grid == small_pile.grid
    top = small_pile.surface_heights()  # per-cell highest particle top
    d = small_pile.material.diameter_m
    # the camera sees the mean surface of a cell: below its highest grain, by less than the rise
    # of a steep flank over half a cell plus a grain
    assert np.all(hm.heights_m <= top + 0.002)
    assert hm.heights_m.max() > top.max() - (d + 0.5 * small_pile.grid.resolution_m)
    # no flip or offset: the sensed centroid sits over the particles' centroid
    w = hm.heights_m.ravel()
    centroid = (hm.centres_m() * w[:, None]).sum(0) / w.sum()
    assert np.allclose(centroid, small_pile.positions()[:, :2].mean(0), atol=0.005)
    # bulk volume seen by the camera vs the particles' solid volume / packing fraction
    m = small_pile.material
    bulk = small_pile.n * m.particle_volume_m3 / m.packing_fraction
    assert hm.volume_m3 == pytest.approx(bulk, rel=0.25)
    depth = small_pile.depth_image()
    assert depth.shape == small_pile.camera.shape
    assert small_pile.camera.pixel_m < small_pile.grid.resolution_m / 4  # finer than the map


def test_sim_backend_episode_runs(tmp_path):
    cfg = _cfg("+task=gather", "init=blob1", "sweeps=2", "volume_m3=3e-4", "seed=1")
    summary = run(cfg, tmp_path)
    assert summary["backend"] == "sim" and summary["material"] == "sand"
    assert summary["sweeps_done"] == 2 and summary["lost_volume_m3"] == 0.0
    steps = (tmp_path / "steps.jsonl").read_text().splitlines()
    assert len(steps) == 2 and '"n_particles"' in steps[0]


def test_default_backend_is_sim():
    cfg = _cfg("+task=gather")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        plain = compose(config_name="config", overrides=["+task=gather"])
    assert plain.backend._target_ == cfg.backend._target_ == "sandsim.world.backends.sim.SimWorld"


_THREADS_SCRIPT = """
import hashlib, numpy as np
from planners.heightmap import Sweep
from sandsim.tasks.inits import InitialDistribution
from sandsim.world.sim import Scene
from sandsim.world.sim.solver import GranularSolver
import os
GranularSolver.PARALLEL_MIN_ACTIVE = 0  # on several threads the passes run as parallel loops
GranularSolver.GPU_LOOPS_ON_CPU = int(os.environ.get("GPU_LOOPS", "0"))  # the GPU's sort and loops
scene = Scene("sand")
scene.spawn(InitialDistribution("blob1", seed=2, pile_radius_m=0.05, jitter_m=0.0), 1.5e-4, np.random.default_rng(5))
scene.execute_sweep(Sweep(np.array([0.18, 0.24]), np.array([0.33, 0.27])), settle=False)
print("digest", hashlib.sha256(scene.solver.positions(spawn_order=True).tobytes()).hexdigest(), scene.n)
"""


def test_results_do_not_depend_on_the_thread_count():
    """Every solver pass is a Jacobi pass (reads a snapshot, writes only its own particle) and the
    cell sort is stable, so spawning, settling and a sweep give bit-identical particles on one
    Taichi thread (serial loops), on two (parallel loops), and on two with the GPU path's
    parallel sort (prefix sums, atomic cell slots sorted afterwards) and active-list compaction."""
    import os

    digests = []
    for threads, gpu_loops in (("1", "0"), ("2", "0"), ("2", "2")):
        env = {**os.environ, "SANDSIM_TAICHI_THREADS": threads, "GPU_LOOPS": gpu_loops}
        r = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        digests.append([ln for ln in r.stdout.splitlines() if ln.startswith("digest")][0])
    assert digests[0] == digests[1] == digests[2]


@pytest.mark.parametrize("gpu_loops", [False, True], ids=["cpu-sort", "gpu-sort"])
@pytest.mark.parametrize("box", [((0.1, 0.15, 0.003), (0.2, 0.25, 0.07)),    # a dense cloud
                                 ((0.0, 0.0, 0.003), (0.5, 0.5, 0.59))])      # the grid needs larger cells
def test_neighbour_lists_match_brute_force(box, gpu_loops):
    """After a rebuild every particle lists exactly the particles within ``d + skin`` of it
    (brute force with a k-d tree), nearest first; also when the occupied box would need more
    than ``MAX_GRID_CELLS`` cells of the list radius; with the serial sort of the CPU and with
    the parallel sort of the GPU path (run here on the CPU)."""
    from sandsim.world.sim import ensure_taichi
    from sandsim.world.sim.materials import load_material
    from sandsim.world.sim.solver import GranularSolver

    ensure_taichi("cpu")
    mat = load_material("sand")
    solver = GranularSolver(mat, bounds_m=(0.0, 0.5, 0.0, 0.5, 0.6)).build(3000)
    solver.GPU_LOOPS_ON_CPU = gpu_loops
    rng = np.random.default_rng(3)
    pos = rng.uniform(*box, (3000, 3)).astype(np.float32)
    pos[:1000] = pos[0] + rng.uniform(-0.02, 0.02, (1000, 3))  # a dense clump inside the sparse cloud
    pos[:1000, 2] = np.clip(pos[:1000, 2], 0.003, 0.5)
    pos = pos[np.argsort(rng.random(len(pos)))]
    solver.set_particles(pos)
    solver.rebuild(everyone=True)
    x = solver.positions(spawn_order=False)  # the rows the neighbour lists index
    nb, nnb = solver.nb.to_numpy(), solver.nnb.to_numpy()
    radius = (2 + solver.params.skin_radii) * mat.radius_m
    tree = cKDTree(x)
    assert solver.max_neighbours <= nb.shape[1]
    for i in range(len(x)):
        mine = nb[i, : nnb[i]]
        want = set(tree.query_ball_point(x[i], radius * (1 - 1e-5))) - {i}
        near_edge = set(tree.query_ball_point(x[i], radius * (1 + 1e-5))) - {i}
        assert want <= set(mine) <= near_edge, i
        d2 = ((x[mine] - x[i]) ** 2).sum(axis=1)
        assert np.all(np.diff(d2) >= -1e-12), i


def test_gpu_sort_matches_the_serial_sort():
    """The GPU path's cell sort (atomic slots, then each cell sorted by particle index) and its
    active-list compaction (a prefix sum of the awake flags) give exactly the serial sort's order,
    active list and neighbour lists, also when the slots are claimed against the index order."""
    from sandsim.world.sim import ensure_taichi
    from sandsim.world.sim.materials import load_material
    from sandsim.world.sim.solver import GranularSolver

    ensure_taichi("cpu")
    mat = load_material("sand")
    pos = np.random.default_rng(4).uniform((0.1, 0.1, 0.003), (0.3, 0.3, 0.06), (4000, 3)).astype(np.float32)
    sleeping = np.zeros(4000, np.int32)
    sleeping[::3] = 1 << 20  # a third asleep: the active list is a real compaction
    got = []
    for mode in (0, 1, 2):
        solver = GranularSolver(mat, bounds_m=(0.0, 0.5, 0.0, 0.5, 0.6)).build(4000)
        solver.GPU_LOOPS_ON_CPU = mode
        solver.set_particles(pos)  # first rebuild: the data re-sorted by cell
        solver.cnt.from_numpy(sleeping[solver.pid.to_numpy()])
        solver.rebuilds = 1  # the next rebuild sorts the index list only
        solver.rebuild()
        got.append([solver.order.to_numpy(), solver.act.to_numpy()[: solver.na], solver.nb.to_numpy(),
                    solver.nnb.to_numpy(), solver.positions(spawn_order=False)])
        assert 0 < solver.na < 4000
    for other in got[1:]:
        for a, b in zip(got[0], other):
            np.testing.assert_array_equal(a, b)


def test_overlap_passes_visit_only_what_can_move():
    """The second and later overlap-bound passes visit only the grains next to one that the pass
    before moved; the result must be bit-identical to visiting every awake grain in every pass
    (a squeezed, overlapping packing, so the passes have plenty to do)."""
    from sandsim.world.sim import ensure_taichi
    from sandsim.world.sim.materials import load_material
    from sandsim.world.sim.solver import GranularSolver

    ensure_taichi("cpu")
    mat = load_material("sand")
    rng = np.random.default_rng(6)
    g = np.stack(np.meshgrid(*[np.arange(12)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = (0.2 + 0.0047 * g + rng.normal(0, 3e-4, g.shape)).astype(np.float32)  # 6 % closer than d
    pos[:, 2] -= 0.2 - 0.003
    got = []
    for visit_all in (False, True):
        solver = GranularSolver(mat, bounds_m=(0.0, 0.5, 0.0, 0.5, 0.6)).build(len(pos))
        solver.OVERLAP_PASSES_VISIT_ALL = visit_all
        solver.set_particles(pos)
        for _ in range(40):
            solver.substep()
        got.append(solver.positions(spawn_order=True))
    assert np.abs(got[0] - pos).max() > 1e-4  # the packing moved
    np.testing.assert_array_equal(got[0], got[1])


def test_woken_grain_falls_like_a_fresh_one():
    """The next substep's prediction is made at the end of a substep; waking grains from outside
    (``wake_all``) must redo it, so a grain woken in mid-air falls exactly like a fresh one."""
    from sandsim.world.sim import ensure_taichi
    from sandsim.world.sim import kernels as K
    from sandsim.world.sim.materials import load_material
    from sandsim.world.sim.solver import GranularSolver

    ensure_taichi("cpu")
    solver = GranularSolver(load_material("sand")).build(1)
    start = np.array([[0.25, 0.25, 0.3]])
    solver.set_particles(start)
    for _ in range(10):
        solver.substep()
    fresh = solver.positions()[0, 2]
    assert fresh < 0.3 - 0.5 * 9.81 * (10 / 480) ** 2 * 0.9  # it fell

    solver.set_particles(start)
    K.set_sleep(solver.cnt, solver.n, solver.params.sleep_substeps)  # asleep in mid-air
    for _ in range(5):
        solver.substep()
    assert solver.positions()[0, 2] == np.float32(0.3)
    solver.wake_all()
    for _ in range(10):
        solver.substep()
    assert solver.positions()[0, 2] == fresh


def test_positions_keep_the_spawn_order_across_rebuilds():
    """The solver re-sorts its particle arrays by cell (every ``RESORT_EVERY`` rebuilds); the public
    readers still return row ``i`` for the ``i``-th particle placed. Over one substep a grain moves
    less than a radius (the time-step check) while any other grain is at least ~d away, so a row
    within a radius of where it was is the same particle."""
    from sandsim.world.sim import Scene

    scene = Scene("sand")
    rng = np.random.default_rng(11)
    g = np.stack(np.meshgrid(np.arange(14), np.arange(14), np.arange(6), indexing="ij"), -1).reshape(-1, 3)
    pos = np.array([0.15, 0.15, 0.01]) + 0.007 * g + rng.uniform(-5e-4, 5e-4, g.shape)
    order = rng.permutation(len(pos))  # placed in no particular cell order
    vel = rng.uniform(-0.4, 0.4, pos.shape)
    scene.place_particles(pos[order], vel[order])
    np.testing.assert_array_equal(scene.positions(), pos[order].astype(np.float32))
    solver, r = scene.solver, scene.material.radius_m
    for _ in range(30):  # the cloud flies apart and falls: grains change cells
        scene.solver.substep()
    a, pid_a = scene.positions(), solver.pid.to_numpy()[: scene.n].copy()
    internal_a = solver.positions(spawn_order=False)
    solver.rebuilds = solver.RESORT_EVERY * 10  # the next substep rebuilds and re-sorts the arrays
    solver._force_rebuild = True
    scene.solver.substep()
    b, pid_b = scene.positions(), solver.pid.to_numpy()[: scene.n]
    assert not np.array_equal(pid_a, pid_b), "the re-sort did not change the solver's order"
    assert np.abs(b - a).max() > 0  # the grains moved
    assert np.linalg.norm(b - a, axis=1).max() < r  # ... and every row is still the same grain
    moved = np.linalg.norm(solver.positions(spawn_order=False) - internal_a, axis=1)
    assert moved.max() > 2 * r  # the internal rows, by contrast, now hold other grains
    assert scene.velocities().shape == scene.positions().shape and scene.asleep().shape == (scene.n,)
