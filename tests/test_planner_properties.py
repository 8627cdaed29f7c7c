"""Property tests on random height maps (hypothesis): the planners never crash, never return NaN or
a sweep outside the workspace, the push model conserves mass, and OT marginals hold."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners import (DiffMapPlanner, Grid, HeightMap, MaxOTPlanner, NoReachableSweep, OursPlanner, Sweep,
                      TargetReached, push, transport_plan)

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def grids(draw):
    nx, ny = draw(st.integers(1, 12)), draw(st.integers(1, 12))
    if nx * ny < 2:
        nx = 2
    res = draw(st.sampled_from([0.01, 0.02, 0.05]))
    origin = (draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0)))
    return Grid((nx, ny), res, origin)


@st.composite
def height_maps(draw, grid):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    empty = draw(st.sampled_from([0.0, 0.3, 0.8, 0.95]))
    scale = draw(st.sampled_from([1e-6, 1e-3, 0.05, 3.0]))
    h = rng.random(grid.shape) * (rng.random(grid.shape) >= empty)
    if draw(st.booleans()):
        h = np.round(h, 1)  # ties and exact zeros: degenerate OT problems
    if not h.sum() > 0:
        h.flat[rng.integers(h.size)] = 1.0
    return HeightMap(h * scale, grid)


@st.composite
def problems(draw):
    grid = draw(grids())
    cur = draw(height_maps(grid))
    tgt = draw(height_maps(grid))
    return cur, tgt, draw(st.integers(0, 2**32 - 1))


PLANNERS = {
    "ours": lambda: OursPlanner(),
    "ours_excess_backs": lambda: OursPlanner(ot_mode="excess", back_offsets_m=(0.0, 0.03, 1.0), alpha_minus=1.0),
    "max_ot": lambda: MaxOTPlanner(),
    "diff_map": lambda: DiffMapPlanner(),
}


def check_sweep(sweep, grid: Grid):
    assert isinstance(sweep, Sweep)
    pts = np.stack([sweep.start_m, sweep.end_m])
    assert np.all(np.isfinite(pts))
    assert np.all(grid.contains(pts))
    assert sweep.length_m > 0


@pytest.mark.parametrize("name", sorted(PLANNERS))
@SETTINGS
@given(problem=problems())
def test_planners_never_crash_or_leave_the_workspace(name, problem):
    cur, tgt, seed = problem
    planner = PLANNERS[name]()
    equal = np.max(np.abs(cur.normalised() - tgt.normalised())) <= planner.match_tol
    try:
        sweep = planner(cur, tgt, np.random.default_rng(seed))
    except TargetReached:
        assert equal, "TargetReached although the maps differ"
        return
    assert not equal
    check_sweep(sweep, cur.grid)
    if name.startswith("ours"):
        assert np.all(np.isfinite(planner.last_info["scores"]))
    after = push(cur, sweep)
    assert after.volume_m3 == pytest.approx(cur.volume_m3, rel=1e-9)


@SETTINGS
@given(problem=problems(), frac=st.tuples(st.floats(0.1, 0.9), st.floats(0.1, 0.9), st.floats(0.1, 0.9),
                                          st.floats(0.1, 0.9)))
def test_sweeps_stay_in_any_smaller_workspace(problem, frac):
    cur, tgt, seed = problem
    x0, x1, y0, y1 = cur.grid.extent_m
    lo = (x0 + (x1 - x0) * min(frac[0], frac[1]) * 0.5, y0 + (y1 - y0) * min(frac[2], frac[3]) * 0.5)
    hi = (x1 - (x1 - x0) * (1 - max(frac[0], frac[1])) * 0.5, y1 - (y1 - y0) * (1 - max(frac[2], frac[3])) * 0.5)
    ws = (lo[0], hi[0], lo[1], hi[1])
    for planner in (OursPlanner(workspace_m=ws, back_offsets_m=(0.0, 0.5)), MaxOTPlanner(workspace_m=ws),
                    DiffMapPlanner(workspace_m=ws)):
        try:
            s = planner(cur, tgt, np.random.default_rng(seed))
        except (TargetReached, NoReachableSweep):
            continue
        assert s.length_m > 0
        for p in (s.start_m, s.end_m):
            assert np.all(np.isfinite(p))
            assert ws[0] - 1e-12 <= p[0] <= ws[1] + 1e-12 and ws[2] - 1e-12 <= p[1] <= ws[3] + 1e-12


@SETTINGS
@given(problem=problems(), mode=st.sampled_from(["full", "excess"]))
def test_ot_marginals_and_cost_on_random_maps(problem, mode):
    cur, tgt, _ = problem
    plan = transport_plan(cur, tgt, mode=mode)
    a, b = cur.normalised(), tgt.normalised()
    if mode == "excess":
        a, b = np.maximum(a - b, 0), np.maximum(b - a, 0)
    n = cur.grid.n_cells
    np.testing.assert_allclose(np.bincount(plan.src, plan.mass, n), a, atol=1e-9)
    np.testing.assert_allclose(np.bincount(plan.tgt, plan.mass, n), b, atol=1e-9)
    assert np.isfinite(plan.cost_m) and plan.cost_m >= 0
    if mode == "excess":
        assert plan.cost_m == pytest.approx(transport_plan(cur, tgt).cost_m, rel=1e-7, abs=1e-12)
