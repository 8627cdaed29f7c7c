"""Physical validation of the simulator (the same checks as ``python -m sandsim.validate``).

Settled piles are built once per module and shared; the long ones are marked slow (they still
run in CI)."""

import numpy as np
import pytest

from sandsim import validate as V


@pytest.fixture(scope="module")
def sand_pile():
    return V.lifted_cylinder_pile("sand", seed=0)


@pytest.fixture(scope="module")
def sand_pile_checks(sand_pile):
    return {c.name: c for c in V.pile_checks(sand_pile)}


def _check(checks, prefix):
    hits = [c for name, c in checks.items() if name.startswith(prefix)]
    assert len(hits) == 1, f"no single check named {prefix!r}: {list(checks)}"
    return hits[0]


@pytest.mark.parametrize("prefix", ["particle count conserved", "non-finite positions", "max overlap",
                                    "resting pile max speed", "resting height map change"])
def test_settled_pile_invariants(sand_pile_checks, prefix):
    c = _check(sand_pile_checks, prefix)
    assert c.passed, c.row()


def test_sand_angle_of_repose_in_dry_sand_range(sand_pile_checks):
    c = _check(sand_pile_checks, "angle of repose, sand")
    assert 30.0 <= c.measured <= 35.0, c.row()


def test_pile_is_a_cone_not_a_column(sand_pile):
    """The lifted tube's material spread out: the deposit is wider than the tube and lower than
    the filled tube (a frozen column would pass the angle fit with nonsense)."""
    x = sand_pile.positions()
    rho = np.hypot(x[:, 0] - 0.25, x[:, 1] - 0.25)
    assert np.quantile(rho, 0.95) > 0.06  # the tube had 0.04 m radius
    assert x[:, 2].max() < 0.07


@pytest.mark.slow
def test_materials_in_range_and_gravel_flatter_than_grit():
    angles = {}
    for name in ("gravel", "grit", "wood_chips"):
        pile = V.lifted_cylinder_pile(name, seed=0)
        rows = {c.name: c for c in V.pile_checks(pile, rest_s=0.25)}
        c = _check(rows, "angle of repose")
        angles[name] = c.measured
        assert c.passed, c.row()
        assert _check(rows, "max overlap").passed
    assert angles["gravel"] < angles["grit"]


@pytest.fixture(scope="module")
def sweep_checks():
    return {c.name: c for c in V.sweep_checks("sand", seed=0)}


@pytest.mark.parametrize("prefix", ["sweep: centroid shift along", "sweep: height-map volume"])
def test_sweep_moves_material_along_and_conserves_volume(sweep_checks, prefix):
    c = _check(sweep_checks, prefix)
    assert c.passed, c.row()


def test_sweep_spills_symmetrically(sweep_checks):
    """On one thread (the suite's setting) a sweep spills material evenly to both sides. With several
    Taichi threads the in-place contact passes race and drift material about 1 cm sideways."""
    c = _check(sweep_checks, "sweep: |centroid shift across")
    assert c.passed, c.row()


@pytest.mark.slow
def test_column_collapse_runout_law():
    """Lube et al. 2004 / Lajeunesse et al. 2004: (R_inf - R0) / R0 = 1.6 a^0.5 for a > 1.7, fitted
    per seed and taken as the median over seeds 0-2 (exponent 0.5 +- 0.15, prefactor 1.6 +- 30 %)."""
    for c in V.collapse_checks("sand"):
        assert c.passed, (c.row(), c.detail)


def test_validation_scenes_use_the_architecture_taichi_runs_on(monkeypatch):
    """``python -m sandsim.validate arch=vulkan`` starts Taichi on Vulkan; every scene it builds
    must then ask for that architecture (they asked for the CPU and stopped with "Taichi already
    runs on 'vulkan'")."""
    import sandsim.world.sim.runtime as runtime

    monkeypatch.setattr(runtime, "current_arch", lambda: "vulkan")
    assert V._scene("sand").solver.arch == "vulkan"


@pytest.fixture(scope="module")
def wall_checks():
    return {c.name: c for c in V.wall_checks("sand", seed=0)}


@pytest.mark.parametrize("prefix", ["particle count", "non-finite", "volume outside", "max overlap",
                                    "height-map volume", "share of the wall strip"])
def test_blade_at_the_walls(wall_checks, prefix):
    """At the default clearances (2 mm beside and behind the blade, 1 cm ahead of its face) sweeps into,
    along and out of the walls keep every grain and carry what stands against a wall."""
    prefix = f"walls at 2 mm: {prefix}"
    c = _check(wall_checks, prefix)
    assert c.passed, c.row()


def test_wall_strip_is_out_of_reach_at_two_diameters():
    """The check can fail: with the blade two diameters off the walls (the clearance before issue 25)
    the along-wall sweep leaves what stood in the strip."""
    rows = {c.name: c for c in V.wall_checks("sand", seed=0, clearance_m=0.01, face_clearance_m=0.01)}
    c = _check(rows, "walls at 10 mm: share of the wall strip")
    assert not c.passed, c.row()
