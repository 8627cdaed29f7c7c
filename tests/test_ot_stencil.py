"""The fast W1 solver (stencil min-cost flow, issue 13): cost within the published bound of the
exact W1, marginals, path decomposition, OURS's choice against POT's, ``solver="auto"``."""

import numpy as np
import pytest

from planners import MaxOTPlanner, OursPlanner
from planners.heightmap import Grid, HeightMap
from planners.ot import (AUTO_STENCIL_ABOVE_CELLS, STENCIL_WORST_CASE_ERROR, _SUPPLY_UNITS, decompose_paths,
                         resolve_solver, stencil_vectors, transport_plan)

NEIGHBOURS = {"stencil": 16, "stencil32": 32}


def random_map(grid: Grid, rng: np.random.Generator, empty_fraction: float = 0.3) -> HeightMap:
    h = rng.random(grid.shape) * (rng.random(grid.shape) >= empty_fraction)
    h.flat[rng.integers(h.size)] += 0.5  # never empty
    return HeightMap(h * 0.01, grid)


def marginals(plan, n_cells):
    return (np.bincount(plan.src, weights=plan.mass, minlength=n_cells),
            np.bincount(plan.tgt, weights=plan.mass, minlength=n_cells))


def test_stencils_are_the_papers():
    for k in (16, 32):
        v = stencil_vectors(k)
        assert len(v) == k and len({tuple(x) for x in v}) == k
        assert np.all(np.gcd(np.abs(v[:, 0]), np.abs(v[:, 1])) == 1)


@pytest.mark.parametrize("solver", ["stencil", "stencil32"])
@pytest.mark.parametrize("seed", range(6))
def test_cost_within_the_stated_bound_of_pots(solver, seed):
    rng = np.random.default_rng([13, seed])
    grid = Grid((12 + seed, 15), 0.02)
    a, b = random_map(grid, rng), random_map(grid, rng)
    exact = transport_plan(a, b, solver="pot", mode="excess").cost_m
    fast = transport_plan(a, b, solver=solver, mode="excess")
    assert fast.solver == solver
    bound = STENCIL_WORST_CASE_ERROR[NEIGHBOURS[solver]]
    # A feasible plan costs at least W1 (up to its marginals' rounding, one unit per cell).
    assert exact * (1 - 1e-4) <= fast.cost_m <= exact * (1 + bound)
    full = transport_plan(a, b, solver=solver, mode="full")
    assert full.cost_m == pytest.approx(fast.cost_m, rel=1e-12)


@pytest.mark.parametrize("solver", ["stencil", "stencil32"])
@pytest.mark.parametrize("mode", ["full", "excess"])
def test_marginals_equal_the_two_maps(solver, mode):
    rng = np.random.default_rng(5)
    grid = Grid((17, 13), 0.01, (0.2, -0.1))
    a, b = random_map(grid, rng), random_map(grid, rng)
    plan = transport_plan(a, b, solver=solver, mode=mode)
    ha, hb = a.normalised(), b.normalised()
    src, tgt = marginals(plan, grid.n_cells)
    moved = np.maximum(ha - hb, 0).sum()
    unit = moved / _SUPPLY_UNITS  # the flow's integer mass unit
    # Rows are exact up to a unit (each source's parcels are rescaled to its mass); a target cell is off
    # by its own rounding (< 1 unit) plus < 1 unit per source cell whose rescaled parcels reach it.
    feeders = np.bincount(plan.tgt[plan.src != plan.tgt], minlength=grid.n_cells)
    if mode == "full":
        np.testing.assert_allclose(src, ha, atol=1.01 * unit)
        assert np.all(np.abs(tgt - hb) <= (1 + feeders) * unit * 1.01)
    else:
        np.testing.assert_allclose(src, np.maximum(ha - hb, 0), atol=1.01 * unit)
        assert np.all(np.abs(tgt - np.maximum(hb - ha, 0)) <= (1 + feeders) * unit * 1.01)
    assert np.all(plan.mass > 0)
    xy = grid.centres_m()
    np.testing.assert_allclose(plan.src_xy_m, xy[plan.src])
    np.testing.assert_allclose(plan.tgt_xy_m, xy[plan.tgt])
    assert plan.cost_m == pytest.approx(float(np.sum(plan.mass * plan.edge_lengths_m)), rel=1e-12)


def test_path_decomposition_conserves_mass():
    # 0 -> 1 -> 2 -> 3 with a branch 1 -> 4 and a second source at 2: sources 0 (5 units) and 2 (3),
    # sinks 3 (6) and 4 (2).
    tails = np.array([0, 1, 2, 1])
    heads = np.array([1, 2, 3, 4])
    flows = np.array([5, 3, 6, 2])
    supply = np.array([5, 0, 3, 0, 0])
    demand = np.array([0, 0, 0, 6, 2])
    src, tgt, units = decompose_paths(tails, heads, flows, supply, demand)
    assert np.all(units > 0)
    np.testing.assert_array_equal(np.bincount(src, weights=units, minlength=5), supply)
    np.testing.assert_array_equal(np.bincount(tgt, weights=units, minlength=5), demand)
    # Every path runs along the arcs: 2 reaches only 3; 0 reaches 3 and 4.
    pairs = {(int(s), int(t)): int(u) for s, t, u in zip(src, tgt, units)}
    assert set(pairs) <= {(0, 3), (0, 4), (2, 3)} and pairs[(2, 3)] <= 3


def test_path_decomposition_of_a_real_flow_conserves_mass():
    from planners.ot import stencil_flow

    rng = np.random.default_rng(3)
    grid = Grid((20, 20), 0.02)
    a, b = random_map(grid, rng).normalised(), random_map(grid, rng).normalised()
    ex, lk = np.maximum(a - b, 0), np.maximum(b - a, 0)
    tails, heads, flows, supply, demand = stencil_flow(ex, lk, grid.shape, 16)
    assert supply.sum() == demand.sum() == _SUPPLY_UNITS
    src, tgt, units = decompose_paths(tails, heads, flows, supply, demand)
    np.testing.assert_array_equal(np.bincount(src, weights=units, minlength=grid.n_cells), supply)
    np.testing.assert_array_equal(np.bincount(tgt, weights=units, minlength=grid.n_cells), demand)
    assert units.sum() == _SUPPLY_UNITS


def test_a_cycle_is_refused():
    with pytest.raises(RuntimeError, match="cycle"):
        decompose_paths(np.array([0, 1]), np.array([1, 0]), np.array([1, 1]), np.array([0, 0]), np.array([0, 0]))


def unique_plan_pair():
    """Three piles of different mass, each with one target cell far closer than any other: the
    exact plan (pile k -> its target) is unique."""
    grid = Grid((30, 30), 0.02)
    a, b = np.zeros(grid.shape), np.zeros(grid.shape)
    for (src, tgt, m) in (((3, 3), (14, 4), 1.0), ((4, 25), (15, 22), 2.0), ((25, 12), (26, 27), 1.5)):
        a[src] += m
        b[tgt] += m
    return HeightMap(a * 0.01, grid), HeightMap(b * 0.01, grid)


@pytest.mark.parametrize("ot_mode", ["full", "excess"])
def test_ours_chooses_the_same_sweep_as_with_pot(ot_mode):
    cur, tgt = unique_plan_pair()
    exact = transport_plan(cur, tgt, solver="pot", mode="excess")
    fast = transport_plan(cur, tgt, solver="stencil", mode="excess")
    np.testing.assert_array_equal(fast.src, exact.src)
    np.testing.assert_array_equal(fast.tgt, exact.tgt)
    np.testing.assert_allclose(fast.mass, exact.mass, rtol=1e-12)
    sweeps = [OursPlanner(solver=s, ot_mode=ot_mode, back_offsets_m=(0.0, 0.04))(cur, tgt, np.random.default_rng(4))
              for s in ("pot", "stencil")]
    np.testing.assert_array_equal(sweeps[0].start_m, sweeps[1].start_m)
    np.testing.assert_array_equal(sweeps[0].end_m, sweeps[1].end_m)
    m = [MaxOTPlanner(solver=s)(cur, tgt, np.random.default_rng(0)) for s in ("pot", "stencil")]
    np.testing.assert_array_equal(m[0].start_m, m[1].start_m)
    np.testing.assert_array_equal(m[0].end_m, m[1].end_m)


def test_auto_is_pot_up_to_the_threshold_and_the_stencil_above():
    assert resolve_solver("auto", AUTO_STENCIL_ABOVE_CELLS) == "pot"
    assert resolve_solver("auto", AUTO_STENCIL_ABOVE_CELLS + 1) == "stencil"
    assert resolve_solver("highs", 10**6) == "highs"
    rng = np.random.default_rng(0)
    small, large = Grid((25, 25), 0.02), Grid((51, 50), 0.01)
    assert transport_plan(random_map(small, rng), random_map(small, rng), solver="auto").solver == "pot"
    assert transport_plan(random_map(large, rng), random_map(large, rng), solver="auto").solver == "stencil"
    assert OursPlanner().solver == "auto" and MaxOTPlanner().solver == "auto"


def test_unknown_solver_names_the_choices():
    with pytest.raises(ValueError, match="stencil32"):
        OursPlanner(solver="fast")


@pytest.mark.parametrize("neighbours", [16, 32])
def test_both_flow_engines_find_the_same_optimum(neighbours):
    """POT's network simplex (bipartite reduction) and OR-tools' cost scaling solve the same stencil
    min-cost flow: equal cost (up to cost scaling's 1/1000-cell rounding) and exact conservation."""
    from planners.ot import _grid_arcs, stencil_flow

    rng = np.random.default_rng(11)
    grid = Grid((23, 19), 0.02)
    a, b = random_map(grid, rng).normalised(), random_map(grid, rng).normalised()
    ex, lk = np.maximum(a - b, 0), np.maximum(b - a, 0)
    arcs = _grid_arcs(grid.shape, neighbours)
    length = {(int(t), int(h)): float(c) for t, h, c in zip(*arcs)}
    costs = {}
    for engine in ("simplex", "cost_scaling"):
        tails, heads, flows, supply, demand = stencil_flow(ex, lk, grid.shape, neighbours, engine=engine)
        net = np.bincount(tails, flows, grid.n_cells) - np.bincount(heads, flows, grid.n_cells)
        np.testing.assert_array_equal(net, supply - demand)
        costs[engine] = sum(f * length[(int(t), int(h))] for t, h, f in zip(tails, heads, flows))
    assert costs["simplex"] == pytest.approx(costs["cost_scaling"], rel=1e-3)
    assert costs["simplex"] <= costs["cost_scaling"] * (1 + 1e-9)  # the simplex uses the exact lengths
    with pytest.raises(ValueError, match="valid: auto, simplex, cost_scaling"):
        stencil_flow(ex, lk, grid.shape, neighbours, engine="lemon")


def test_coarse_mean_distance_tells_local_from_far_transport():
    """``engine="auto"`` picks the flow engine by this estimate above 100 x 100 cells."""
    from planners.ot import coarse_mean_distance_cells

    rng = np.random.default_rng(4)
    grid = Grid((120, 120), 0.01)
    a, b = random_map(grid, rng).normalised(), random_map(grid, rng).normalised()
    local = coarse_mean_distance_cells(np.maximum(a - b, 0), np.maximum(b - a, 0), grid.shape)
    blob = np.zeros(grid.shape)
    blob[10:20, 10:20] = 1.0
    far = coarse_mean_distance_cells(blob.ravel() / blob.sum(), np.full(grid.n_cells, 1 / grid.n_cells), grid.shape)
    assert local < 4 <= far
    # a 10 x 10 square spread over the 120 x 120 map: the true mean distance is about 60 cells
    assert 40 < far < 90
