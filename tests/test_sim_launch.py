"""Fewer launches, same bits: many substeps per launch, saved and restored solver states, the cache
of settled piles (issue 26)."""

import numpy as np
import pytest

from planners.heightmap import Grid, Sweep
from sandsim.tasks.inits import InitialDistribution
from sandsim.world.sim import Scene
from sandsim.world.sim.solver import GranularSolver

SWEEPS = [Sweep(np.array([0.17, 0.25]), np.array([0.34, 0.27])),
          Sweep(np.array([0.33, 0.20]), np.array([0.20, 0.31]))]


def _pile(volume_m3=1.2e-4, seed=3):
    scene = Scene("sand")
    scene.spawn(InitialDistribution("blob1", seed=seed, pile_radius_m=0.05), volume_m3,
                np.random.default_rng(seed), settle=False)
    return scene


def _fingerprint(scene):
    s = scene.solver
    return (scene.positions(), scene.velocities(), scene.asleep(), s.rebuilds, s.substeps, s.time_s, s.na,
            s.max_neighbours)


def _same(a, b):
    for u, v in zip(a, b):
        if isinstance(u, np.ndarray):
            assert np.array_equal(u, v)
        else:
            assert u == v


def _episode(scene):
    infos = [scene.settle(0.6)]
    for sw in SWEEPS:
        info = scene.execute_sweep(sw)
        info.pop("wall_s")
        infos.append(info)
    return infos


def test_many_substeps_per_launch_give_the_bits_of_one_launch_each(monkeypatch):
    """kernels.substeps takes the host's decisions (rebuild, re-sort, rest test, tool poses) on the
    device in the same arithmetic: settling and two sweeps end bit-identical to one launch per
    substep, and so do the settle and sweep infos."""
    runs = []
    for multi in (True, False):
        monkeypatch.setattr(GranularSolver, "MULTI_STEP", multi)
        scene = _pile()
        runs.append((_episode(scene), _fingerprint(scene)))
    assert runs[0][0] == runs[1][0]
    _same(runs[0][1], runs[1][1])


def test_short_launches_and_a_step_at_a_time_agree(monkeypatch):
    """Launch boundaries anywhere (3 substeps a launch) change nothing, rest test included."""
    monkeypatch.setattr(GranularSolver, "MAX_STEPS_PER_LAUNCH", 3)
    a = _pile()
    ia = _episode(a)
    monkeypatch.setattr(GranularSolver, "MULTI_STEP", False)
    b = _pile()
    assert ia == _episode(b)
    _same(_fingerprint(a), _fingerprint(b))


def test_a_restored_state_continues_bit_for_bit():
    a = _pile()
    a.settle(0.5)
    state = a.state()
    b = Scene("sand")
    b.restore(state)
    _same(_fingerprint(a), _fingerprint(b))
    for sw in SWEEPS:
        ia, ib = a.execute_sweep(sw), b.execute_sweep(sw)
        ia.pop("wall_s"), ib.pop("wall_s")
        assert ia == ib
    _same(_fingerprint(a), _fingerprint(b))
    assert np.array_equal(a.heightmap().heights_m, b.heightmap().heights_m)


def _world(tmp_path, cache: bool, **kw):
    from sandsim.world.backends.sim import SimWorld

    return SimWorld(Grid.for_workspace((0.5, 0.5), 0.02), 1.2e-4, pile_cache=cache,
                    pile_cache_dir=str(tmp_path / "piles"), initial_settle_s=0.8, **kw)


def test_the_pile_cache_restores_what_settling_gives(tmp_path):
    """A second reset of the same pile is a cache hit, and the episode from it (observations and
    a sweep) is bit-identical to one that settled the pile itself; a damaged entry is settled
    again."""
    init = InitialDistribution("blob1", seed=4, pile_radius_m=0.05)
    runs = []
    for cache in (False, True, True):
        w = _world(tmp_path, cache)
        w.reset(init)
        before = w.observe().heights_m
        info = w.execute(SWEEPS[0])
        info.pop("wall_s")
        runs.append((w.reset_info, before, info, w.observe().heights_m, w.particles_m()))
    assert runs[0][0].get("pile_cache") is None
    assert runs[1][0]["pile_cache"] == "stored" and runs[2][0]["pile_cache"] == "hit"
    strip = [{k: v for k, v in r[0].items() if k != "pile_cache"} for r in runs]
    assert strip[0] == strip[1] == strip[2]
    for r in runs[1:]:
        assert np.array_equal(r[1], runs[0][1]) and r[2] == runs[0][2]
        assert np.array_equal(r[3], runs[0][3]) and np.array_equal(r[4], runs[0][4])
    entries = list((tmp_path / "piles").glob("*.npz"))
    assert len(entries) == 1
    entries[0].write_bytes(b"not an npz")
    w = _world(tmp_path, True)
    w.reset(init)
    assert w.reset_info["pile_cache"] == "stored"
    assert np.array_equal(w.particles_m(), _settled(tmp_path, init))


def _settled(tmp_path, init):
    w = _world(tmp_path, False)
    w.reset(init)
    return w.particles_m()


def test_the_pile_cache_key_changes_with_what_the_pile_depends_on(tmp_path):
    from sandsim.world.sim.pile_cache import PileCache

    cache = PileCache(tmp_path)
    scene = Scene("sand")
    pos = scene.spawn_positions(InitialDistribution("blob1", seed=1), 500, np.random.default_rng(1))
    k = cache.key(scene, pos, 4.0, 1e-3, "cpu")
    assert k == cache.key(Scene("sand"), pos.copy(), 4.0, 1e-3, "cpu")
    moved = pos.copy()
    moved[0, 0] += 1e-6
    other = Scene("sand")
    other.solver.params.iterations = 5
    assert len({k, cache.key(scene, moved, 4.0, 1e-3, "cpu"), cache.key(scene, pos, 3.0, 1e-3, "cpu"),
                cache.key(other, pos, 4.0, 1e-3, "cpu"), cache.key(Scene("gravel"), pos, 4.0, 1e-3, "cpu"),
                cache.key(scene, pos, 4.0, 1e-3, "cuda")}) == 6


@pytest.mark.parametrize("key,value", [("pile_cache", "yes"), ("pile_cache_dir", 3)])
def test_bad_pile_cache_settings_are_refused(tmp_path, key, value):
    from sandsim.world.backends.sim import SimWorld

    with pytest.raises(ValueError, match=f"backend.{key}="):
        SimWorld(Grid.for_workspace((0.5, 0.5), 0.02), 1e-4, **{key: value})
