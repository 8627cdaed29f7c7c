"""Exact OT between height maps: marginals, solver agreement, closed-form W1, excess mode, bad input,
the default solver."""

import inspect

import numpy as np
import pytest

from planners import LookaheadPlanner, MaxOTPlanner, OursPlanner
from planners.heightmap import EmptyHeightMapError, Grid, HeightMap
from planners.ot import AUTO_STENCIL_ABOVE_CELLS, DEFAULT_SOLVER, SOLVERS, emd_m, transport_plan


def random_map(grid: Grid, rng: np.random.Generator, empty_fraction: float = 0.3) -> HeightMap:
    h = rng.random(grid.shape) * (rng.random(grid.shape) >= empty_fraction)
    h.flat[rng.integers(h.size)] += 0.5  # never empty
    return HeightMap(h * 0.01, grid)


def blob(grid: Grid, centre_cells, radius_cells: float = 2.5) -> HeightMap:
    i, j = np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij")
    d2 = (i - centre_cells[0]) ** 2 + (j - centre_cells[1]) ** 2
    return HeightMap(np.maximum(radius_cells**2 - d2, 0.0) * 1e-3, grid)


def marginals(plan, n_cells):
    src = np.bincount(plan.src, weights=plan.mass, minlength=n_cells)
    tgt = np.bincount(plan.tgt, weights=plan.mass, minlength=n_cells)
    return src, tgt


@pytest.mark.parametrize("mode", ["full", "excess"])
def test_marginals_hold(mode):
    rng = np.random.default_rng(1)
    grid = Grid((9, 7), 0.02, (0.1, -0.05))
    a, b = random_map(grid, rng), random_map(grid, rng)
    plan = transport_plan(a, b, mode=mode)
    src, tgt = marginals(plan, grid.n_cells)
    ha, hb = a.normalised(), b.normalised()
    if mode == "full":
        np.testing.assert_allclose(src, ha, atol=1e-12)
        np.testing.assert_allclose(tgt, hb, atol=1e-12)
        assert plan.mass.sum() == pytest.approx(1.0, abs=1e-12)
    else:
        np.testing.assert_allclose(src, np.maximum(ha - hb, 0), atol=1e-12)
        np.testing.assert_allclose(tgt, np.maximum(hb - ha, 0), atol=1e-12)
    assert np.all(plan.mass > 0)
    # A network-simplex vertex has at most N_S + N_T - 1 non-zeros.
    assert plan.mass.size <= np.count_nonzero(src) + np.count_nonzero(tgt) - 1
    # Edge geometry and the reported cost agree with the cell centres.
    xy = grid.centres_m()
    np.testing.assert_allclose(plan.src_xy_m, xy[plan.src])
    np.testing.assert_allclose(plan.tgt_xy_m, xy[plan.tgt])
    assert plan.cost_m == pytest.approx(float(np.sum(plan.mass * plan.edge_lengths_m)), rel=1e-12)


def test_costs_agree_across_solvers():
    rng = np.random.default_rng(7)
    grid = Grid((5, 6), 0.02)
    a, b = random_map(grid, rng, 0.4), random_map(grid, rng, 0.4)
    costs = {s: transport_plan(a, b, solver=s).cost_m for s in SOLVERS}
    assert costs["pot"] > 0.01
    assert costs["highs"] == pytest.approx(costs["pot"], rel=1e-8)
    assert costs["clarabel"] == pytest.approx(costs["pot"], rel=1e-6)
    # Every solver's plan is feasible (Clarabel's after thresholding, to its tolerance).
    for s in ("highs", "clarabel"):
        src, tgt = marginals(transport_plan(a, b, solver=s), grid.n_cells)
        np.testing.assert_allclose(src, a.normalised(), atol=1e-6)
        np.testing.assert_allclose(tgt, b.normalised(), atol=1e-6)


@pytest.mark.parametrize("shift_cells", [(3, 0), (0, -2), (3, 4), (-1, 2)])
@pytest.mark.parametrize("solver", ["pot", "highs"])
def test_translated_blob_distance_is_the_shift(shift_cells, solver):
    """W1(mu, mu shifted by v) = |v| for a Euclidean ground cost (Villani 2009, Remark 6.5)."""
    grid = Grid((14, 14), 0.02)
    a = blob(grid, (5, 6))
    b = blob(grid, (5 + shift_cells[0], 6 + shift_cells[1]))
    shift_m = 0.02 * float(np.hypot(*shift_cells))
    assert emd_m(a, b, solver=solver) == pytest.approx(shift_m, rel=1e-9)
    assert transport_plan(a, b, solver=solver).cost_m == pytest.approx(shift_m, rel=1e-9)


def test_excess_mode_gives_the_full_cost():
    rng = np.random.default_rng(3)
    grid = Grid((12, 10), 0.02)
    for _ in range(5):
        a, b = random_map(grid, rng), random_map(grid, rng)
        full = transport_plan(a, b, mode="full")
        excess = transport_plan(a, b, mode="excess")
        assert excess.cost_m == pytest.approx(full.cost_m, rel=1e-9)
        assert np.all(excess.edge_lengths_m > 0)  # no mass "moves" onto its own cell
        assert excess.mass.sum() < 1.0


def test_identical_maps_cost_nothing():
    rng = np.random.default_rng(4)
    grid = Grid((6, 6), 0.02)
    a = random_map(grid, rng)
    assert emd_m(a, a) == 0.0
    full = transport_plan(a, a)
    assert full.cost_m == pytest.approx(0.0, abs=1e-15)
    assert np.all(full.src == full.tgt)
    excess = transport_plan(a, a, mode="excess")
    assert excess.mass.size == 0 and excess.cost_m == 0.0


def test_scale_invariance_and_symmetry():
    rng = np.random.default_rng(5)
    grid = Grid((8, 8), 0.02)
    a, b = random_map(grid, rng), random_map(grid, rng)
    assert emd_m(a, b) == pytest.approx(emd_m(b, a), rel=1e-9)
    assert emd_m(a.with_heights(a.heights_m * 7.5), b) == pytest.approx(emd_m(a, b), rel=1e-9)


def test_bad_input():
    grid = Grid((4, 4), 0.02)
    a = HeightMap(np.ones((4, 4)), grid)
    with pytest.raises(ValueError, match="pot, highs, clarabel"):
        transport_plan(a, a, solver="magic")
    with pytest.raises(ValueError, match="full, excess"):
        transport_plan(a, a, mode="half")
    with pytest.raises(EmptyHeightMapError, match="source"):
        transport_plan(grid.zeros(), a)
    with pytest.raises(EmptyHeightMapError, match="target"):
        transport_plan(a, grid.zeros())
    other = HeightMap(np.ones((4, 4)), Grid((4, 4), 0.01))
    with pytest.raises(ValueError, match="different grids"):
        transport_plan(a, other)


def test_one_default_solver_for_the_library_and_the_planners():
    """transport_plan and every planner solve with DEFAULT_SOLVER, "auto", unless told otherwise."""
    assert DEFAULT_SOLVER == "auto"
    assert inspect.signature(transport_plan).parameters["solver"].default == DEFAULT_SOLVER
    for planner in (OursPlanner, MaxOTPlanner):   # LOOKAHEAD solves with its OURS's
        assert inspect.signature(planner).parameters["solver"].default == DEFAULT_SOLVER, planner
    assert OursPlanner().solver == MaxOTPlanner().solver == LookaheadPlanner().ours.solver == DEFAULT_SOLVER


@pytest.mark.parametrize("mode", ["full", "excess"])
@pytest.mark.parametrize("shape,solver", [((50, 50), "pot"), ((51, 50), "stencil")])
def test_the_default_is_pot_up_to_50_by_50_cells_and_the_stencil_above(shape, solver, mode):
    """The default's plan is, edge for edge, POT's up to 2500 cells (what the default gave before it
    was "auto") and the 16-neighbour stencil's above."""
    grid = Grid(shape, 0.01)
    assert (grid.n_cells <= AUTO_STENCIL_ABOVE_CELLS) == (solver == "pot")
    rng = np.random.default_rng(7)
    a, b = random_map(grid, rng), random_map(grid, rng)
    default, explicit = transport_plan(a, b, mode=mode), transport_plan(a, b, solver=solver, mode=mode)
    assert default.solver == explicit.solver == solver
    for field in ("src", "tgt", "mass"):
        np.testing.assert_array_equal(getattr(default, field), getattr(explicit, field))
    assert default.cost_m == explicit.cost_m


def test_ot_is_imported_without_scipy_stats_and_the_episode_imports_neither():
    """``import sandsim.experiment.episode`` imports neither POT nor scipy.sparse (an episode needs them only once
    it solves); POT comes in without ``ot.datasets``'s scipy.stats (about 1 s), and ``ot.datasets``
    still works when used."""
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys\n"
        "import sandsim.experiment.episode\n"
        "print(sorted(m for m in ('ot', 'scipy.sparse', 'scipy.stats') if m in sys.modules))\n"
        "from planners.ot import _pot, transport_plan\n"
        "ot = _pot()\n"
        "import numpy as np\n"
        "assert ot.emd2(np.ones(2) / 2, np.ones(2) / 2, 1 - np.eye(2)) == 0.0\n"
        "print('scipy.stats' in sys.modules)\n"
        "from ot.datasets import make_1D_gauss\n"
        "assert make_1D_gauss(5, 2, 1).shape == (5,) and ot.datasets.make_1D_gauss is make_1D_gauss\n"
        "print('scipy.stats' in sys.modules)\n")
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["[]", "False", "True"], res.stdout


def test_a_repeated_problem_is_solved_once_and_its_plan_is_a_fresh_copy(grid, monkeypatch):
    """The episode's metric and its planner's next step ask for the same plan: the second call returns
    the first one's plan (bit for bit) without solving again; a changed map, mode or solver solves anew."""
    import planners.ot as ot_mod

    rng = np.random.default_rng(7)
    a, b = random_map(grid, rng), random_map(grid, rng)
    solves = []
    real = ot_mod._solve_pot
    monkeypatch.setattr(ot_mod, "_solve_pot", lambda *args: solves.append(1) or real(*args))
    monkeypatch.setattr(ot_mod, "_plan_memo", [])
    monkeypatch.setattr(ot_mod, "PLAN_MEMO_SIZE", 2)   # the default (a benchmark's main switches it off)
    first = transport_plan(a, b, solver="pot", mode="excess")
    first_mass = first.mass.copy()
    first.mass[:] = -1.0  # a caller's changes do not reach the kept plan
    again = transport_plan(HeightMap(a.heights_m.copy(), grid), b, solver="auto", mode="excess")
    assert len(solves) == 1
    assert again.mass.tobytes() == first_mass.tobytes() and again.cost_m == emd_m(a, b)
    assert len(solves) == 1  # emd_m: the same problem again
    transport_plan(a, b, solver="pot", mode="full")
    transport_plan(a, HeightMap(b.heights_m * 2, grid), solver="pot", mode="excess")
    assert len(solves) == 3
    monkeypatch.setattr(ot_mod, "PLAN_MEMO_SIZE", 0)
    monkeypatch.setattr(ot_mod, "_plan_memo", [])
    fresh = transport_plan(a, b, solver="pot", mode="excess")
    assert len(solves) == 4 and fresh.mass.tobytes() == first_mass.tobytes()
