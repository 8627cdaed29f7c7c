"""OURS, MAX-OT and DIFF-MAP: built from their YAML files, valid in-workspace sweeps, the stop and
error cases, and OURS's vectorised proxy score against a naive loop over the paper's formula."""

from pathlib import Path

import numpy as np
import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from planners import (DiffMapPlanner, EmptyHeightMapError, Grid, HeightMap, MaxOTPlanner, OursPlanner, Sweep,
                      TargetReached, push, score_sweeps, transport_plan)

CONF = Path(__file__).resolve().parent.parent / "conf" / "planner"
NAMES = ("ours", "max_ot", "diff_map")


def from_yaml(name: str, **overrides):
    cfg = OmegaConf.load(CONF / f"{name}.yaml")
    return instantiate(cfg, **overrides)


def pile(grid: Grid, centre_m, radius_m: float) -> HeightMap:
    xy = grid.centres_m()
    d = np.linalg.norm(xy - np.asarray(centre_m), axis=1)
    return HeightMap(np.maximum(radius_m**2 - d**2, 0.0).reshape(grid.shape), grid)


@pytest.fixture
def pair(grid):
    """A pile in the lower left and a disk target in the upper right, same volume."""
    cur = pile(grid, (0.15, 0.15), 0.1).scaled_to_volume(1e-3)
    xy = grid.centres_m()
    disk = (np.linalg.norm(xy - (0.35, 0.33), axis=1) <= 0.08).reshape(grid.shape).astype(float)
    return cur, HeightMap(disk, grid).scaled_to_volume(1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_yaml_builds_the_planner(name):
    planner = from_yaml(name)
    assert planner.name == name
    assert planner.width_m == 0.07
    assert isinstance(planner, {"ours": OursPlanner, "max_ot": MaxOTPlanner, "diff_map": DiffMapPlanner}[name])


def test_ours_yaml_has_the_paper_defaults():
    for name in ("ours", "ours_paper"):
        p = from_yaml(name)
        assert (p.alpha_plus, p.alpha_minus, p.n_samples, p.delta_refine_m) == (1.0, 100.0, 10, 0.02)
    paper = from_yaml("ours_paper")
    assert paper.back_offsets_m == (0.0,) and paper.ot_mode == "full" and paper.delta_min_m is None
    ours = from_yaml("ours")  # the shipped extensions, measured in benchmarks/RESULTS.md
    assert 0.0 in ours.back_offsets_m and ours.ot_mode == "excess" and ours.delta_min_m == 0.03
    assert paper.proxy == "paper"
    assert (ours.proxy, ours.gain_overlap) == ("gain", 0.65)   # the held-out setting (benchmarks/headroom)
    assert (ours.gain_stall_sweeps, ours.gain_stall_drop) == (3, 0.05)
    assert ours.model_pick == 10 and ours._model is not None and paper.model_pick == 0   # the learned pick (h28)


@pytest.mark.parametrize("name", NAMES)
def test_returns_a_valid_sweep_in_the_workspace(name, pair, rng):
    cur, tgt = pair
    planner = from_yaml(name)
    for _ in range(5):
        sweep = planner(cur, tgt, rng)
        assert isinstance(sweep, Sweep)
        assert sweep.width_m == 0.07
        assert sweep.length_m >= cur.resolution_m - 1e-9
        assert np.all(cur.grid.contains(np.stack([sweep.start_m, sweep.end_m])))
        # A sweep from the pile towards the target: it moves material, and closer to the target.
        moved = push(cur, sweep)
        assert not np.array_equal(moved.heights_m, cur.heights_m)
        assert np.dot(sweep.direction, np.array([0.35, 0.33]) - np.array([0.15, 0.15])) > 0


@pytest.mark.parametrize("name", NAMES)
def test_sweeps_stay_in_a_smaller_workspace(name, pair, rng):
    cur, tgt = pair
    ws = (0.1, 0.4, 0.12, 0.38)
    planner = from_yaml(name, workspace_m=ws)
    for _ in range(10):
        s = planner(cur, tgt, rng)
        for p in (s.start_m, s.end_m):
            assert ws[0] <= p[0] <= ws[1] and ws[2] <= p[1] <= ws[3]


@pytest.mark.parametrize("name", NAMES)
def test_target_reached_when_current_equals_target(name, pair, rng):
    cur, _ = pair
    with pytest.raises(TargetReached):
        from_yaml(name)(cur, cur, rng)
    # The same shape at another volume is the same normalised distribution.
    with pytest.raises(TargetReached):
        from_yaml(name)(cur, cur.scaled_to_volume(2e-3), rng)


@pytest.mark.parametrize("name", NAMES)
def test_empty_current_map_is_an_error(name, pair, grid, rng):
    _, tgt = pair
    with pytest.raises(EmptyHeightMapError, match="no material"):
        from_yaml(name)(grid.zeros(), tgt, rng)


@pytest.mark.parametrize("name", NAMES)
def test_bad_input(name, pair, rng):
    cur, tgt = pair
    with pytest.raises(ValueError, match="different grids"):
        from_yaml(name)(cur, HeightMap(np.ones((5, 5)), Grid((5, 5), 0.1)), rng)
    with pytest.raises(TypeError):
        from_yaml(name)(cur.heights_m, tgt, rng)
    cls = type(from_yaml(name))
    with pytest.raises(ValueError, match="width_m"):
        cls(width_m=-0.07)
    with pytest.raises(ValueError, match="workspace_m"):
        cls(workspace_m=(0.5, 0.1, 0.0, 0.5))


def naive_scores(starts, ends, width, plan, alpha_plus, alpha_minus):
    """g(T, a) = sum_i 1_P(X_S,i) sum_j T_ij r(i, j), one candidate and one edge at a time."""
    out = []
    for x0, x1 in zip(starts, ends):
        sweep = Sweep(x0, x1, width)
        n_fw, length = sweep.direction, sweep.length_m
        g = 0.0
        for k in range(plan.mass.size):
            xs, xt = plan.src_xy_m[k], plan.tgt_xy_m[k]
            if not sweep.in_patch(xs):
                continue
            s = float(np.dot(xs - x0, n_fw))
            t_fw = (length - s) * n_fw                # push model: to the end line, lateral offset kept
            t_edge = xt - xs
            t_error = xt - (xs + t_fw)
            r = alpha_plus * max(np.dot(n_fw, t_edge), 0.0) + alpha_minus * min(np.dot(n_fw, t_error), 0.0)
            g += plan.mass[k] * r
        out.append(g)
    return np.array(out)


@pytest.mark.parametrize("alphas", [(1.0, 100.0), (1.0, 1.0), (2.5, 0.0)])
def test_vectorised_scores_equal_the_naive_double_loop(pair, rng, alphas):
    cur, tgt = pair
    plan = transport_plan(cur, tgt)
    planner = OursPlanner(alpha_plus=alphas[0], alpha_minus=alphas[1], back_offsets_m=(0.0, 0.04))
    starts, ends = planner.candidates(plan, cur.resolution_m, rng, cur.grid.extent_m)
    assert starts.shape[0] > 20
    fast = score_sweeps(starts, ends, 0.07, plan.src_xy_m, plan.tgt_xy_m, plan.mass, *alphas)
    slow = naive_scores(starts, ends, 0.07, plan, *alphas)
    np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-15)
    assert np.ptp(fast) > 0


def test_bounding_box_scoring_equals_the_dense_scores(pair, rng, monkeypatch):
    """Large maps score each candidate against the edges in its bounding box only: same scores."""
    import planners.ours as ours_module

    cur, tgt = pair
    plan = transport_plan(cur, tgt)
    starts, ends = OursPlanner(back_offsets_m=(0.0, 0.08)).candidates(plan, cur.resolution_m, rng,
                                                                       cur.grid.extent_m)
    args = (starts, ends, 0.07, plan.src_xy_m, plan.tgt_xy_m, plan.mass, 1.0, 100.0)
    dense = score_sweeps(*args)
    monkeypatch.setattr(ours_module, "DENSE_SCORE_MAX_PAIRS", 0)
    boxed = score_sweeps(*args)
    np.testing.assert_allclose(boxed, dense, rtol=1e-10, atol=1e-15)
    assert np.ptp(dense) > 0


def test_ours_returns_its_best_candidate(pair, rng):
    cur, tgt = pair
    planner = OursPlanner()
    sweep = planner(cur, tgt, rng)
    info = planner.last_info
    best = info["best"]
    assert best == int(np.argmax(info["scores"]))
    np.testing.assert_allclose(sweep.start_m, info["candidate_starts_m"][best])
    np.testing.assert_allclose(sweep.end_m, info["candidate_ends_m"][best])
    assert sweep.meta["score"] == pytest.approx(info["scores"].max())
    # The planner scores only edges near the candidates; that must not change any score.
    plan = info["plan"]
    full = score_sweeps(info["candidate_starts_m"], info["candidate_ends_m"], 0.07, plan.src_xy_m, plan.tgt_xy_m,
                        plan.mass, planner.alpha_plus, planner.alpha_minus)
    np.testing.assert_allclose(info["scores"], full, rtol=1e-12, atol=1e-15)


def test_ours_candidates_follow_the_paper(pair, rng):
    """Starts are sampled source cells, ends lie on the edge towards X_T,j every delta_refine, the
    full edge included, and no candidate is shorter than delta_min."""
    cur, tgt = pair
    plan = transport_plan(cur, tgt)
    planner = OursPlanner()
    starts, ends = planner.candidates(plan, cur.resolution_m, rng)
    src = {tuple(np.round(p, 9)) for p in plan.src_xy_m}
    assert all(tuple(np.round(s, 9)) in src for s in starts)
    lengths = np.linalg.norm(ends - starts, axis=1)
    assert lengths.min() >= cur.resolution_m - 1e-9
    full_edges = {(tuple(np.round(a, 9)), tuple(np.round(b, 9))) for a, b in zip(plan.src_xy_m, plan.tgt_xy_m)}
    # every sampled edge contributes its full length as one candidate
    n_full = sum((tuple(np.round(a, 9)), tuple(np.round(b, 9))) in full_edges for a, b in zip(starts, ends))
    assert n_full >= planner.n_samples
    # interpolated ends are whole multiples of delta_refine from the start (or the full edge)
    k = lengths / planner.delta_refine_m
    on_grid = np.isclose(k, np.round(k), atol=1e-9)
    assert np.mean(on_grid) > 0.5


def test_one_cell_edges_are_not_lost_to_rounding(rng):
    """Adjacent cell centres can be a few 1e-17 m closer than one cell; such edges still count."""
    grid = Grid((25, 1), 0.02)
    a, b = np.zeros((25, 1)), np.zeros((25, 1))
    a[1, 0], b[2, 0] = 1.0, 1.0   # x = 0.03 -> 0.05: 0.019999999999999997 m apart in floating point
    cur, tgt = HeightMap(a, grid), HeightMap(b, grid)
    for planner in (OursPlanner(), DiffMapPlanner(), MaxOTPlanner()):
        sweep = planner(cur, tgt, rng)
        np.testing.assert_allclose(push(cur, sweep).heights_m, b)


def test_back_offsets_start_behind_the_cell_inside_the_workspace(pair, rng):
    cur, tgt = pair
    plan = transport_plan(cur, tgt)
    backs = (0.0, 0.04, 0.5)
    planner = OursPlanner(back_offsets_m=backs)
    starts, ends = planner.candidates(plan, cur.resolution_m, rng, cur.grid.extent_m)
    assert np.all(cur.grid.contains(starts))
    base = OursPlanner().candidates(plan, cur.resolution_m, np.random.default_rng(12345))
    assert starts.shape[0] > base[0].shape[0]
    # Each backed-off start lies on the line through its end and the sampled cell, behind that cell.
    src = plan.src_xy_m
    for s, e in zip(starts, ends):
        u = (e - s) / np.linalg.norm(e - s)
        rel = src - s
        along, across = rel @ u, rel @ np.array([-u[1], u[0]])
        assert np.any((np.abs(across) < 1e-9) & (along >= -1e-9))
    # The longest back-off is cut at the workspace boundary.
    x0, x1, y0, y1 = cur.grid.extent_m
    on_wall = np.isclose(starts[:, 0], x0) | np.isclose(starts[:, 0], x1) | np.isclose(starts[:, 1], y0) | \
        np.isclose(starts[:, 1], y1)
    assert on_wall.any()
    sweep = planner(cur, tgt, rng)
    assert np.all(cur.grid.contains(np.stack([sweep.start_m, sweep.end_m])))


def test_ours_option_validation():
    with pytest.raises(ValueError, match="back_offsets_m"):
        OursPlanner(back_offsets_m=(-0.1,))
    with pytest.raises(ValueError, match="back_offsets_m"):
        OursPlanner(back_offsets_m=())
    with pytest.raises(ValueError, match="n_samples"):
        OursPlanner(n_samples=0)
    with pytest.raises(ValueError, match="delta_refine_m"):
        OursPlanner(delta_refine_m=0.0)
    with pytest.raises(ValueError, match="alpha"):
        OursPlanner(alpha_minus=-1.0)
    with pytest.raises(ValueError, match="pot, highs, clarabel"):
        OursPlanner(solver="magic")
    with pytest.raises(ValueError, match="delta_min_m"):
        DiffMapPlanner(delta_min_m=-0.01)


def test_max_ot_takes_the_strongest_nontrivial_edge(pair, rng):
    cur, tgt = pair
    planner = MaxOTPlanner()
    sweep = planner(cur, tgt, rng)
    plan = planner.last_info["plan"]
    nontrivial = plan.src != plan.tgt
    k = planner.last_info["edge"]
    assert plan.mass[k] == plan.mass[nontrivial].max()
    np.testing.assert_allclose(sweep.start_m, plan.src_xy_m[k])
    np.testing.assert_allclose(sweep.end_m, plan.tgt_xy_m[k])


def test_diff_map_goes_from_excess_to_lack(pair, rng):
    cur, tgt = pair
    planner = DiffMapPlanner()
    xy = cur.centres_m()
    for _ in range(20):
        s = planner(cur, tgt, rng)
        i = int(np.argmin(np.linalg.norm(xy - s.start_m, axis=1)))
        j = int(np.argmin(np.linalg.norm(xy - s.end_m, axis=1)))
        assert planner.last_info["excess"][i] > 0
        assert planner.last_info["lack"][j] > 0


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_sweep(name, pair):
    cur, tgt = pair
    a = from_yaml(name)(cur, tgt, np.random.default_rng(9))
    b = from_yaml(name)(cur, tgt, np.random.default_rng(9))
    assert a == b


def test_ours_closes_in_on_a_gather_target(pair, rng):
    """Ten sweeps of OURS on the push model reduce the EMD to the target by more than half."""
    from planners import emd_mm

    cur, tgt = pair
    planner = OursPlanner()
    e0 = emd_mm(cur, tgt)
    for _ in range(10):
        cur = push(cur, planner(cur, tgt, rng))
    assert emd_mm(cur, tgt) < 0.5 * e0


@pytest.mark.parametrize("name", ["ours_paper", "max_ot", "diff_map"])
def test_material_out_of_reach_is_reported(name, grid, rng):
    """Material and target both beyond the reachable workspace on one row: every sweep clamps to a point.
    (With back-offsets, planner=ours can still start inside the workspace, so it is not asked here.)"""
    from planners import NoReachableSweep

    a, b = np.zeros(grid.shape), np.zeros(grid.shape)
    a[20, 2], b[24, 2] = 1.0, 1.0   # x = 0.41 m and 0.49 m, beyond x_max = 0.3 m
    with pytest.raises(NoReachableSweep, match="workspace"):
        from_yaml(name, workspace_m=(0.0, 0.3, 0.0, 0.5))(HeightMap(a, grid), HeightMap(b, grid), rng)


def test_benchmark_scripts_run(tmp_path, capsys):
    """The push-model evaluation and the planner benchmark run end to end on a tiny budget."""
    from benchmarks.comparison import eval_push_model
    from benchmarks.speed import bench_planner

    res = eval_push_model.run_one("gather", "uniform", "ours", 0, 3, [])
    assert res["sweeps_done"] == 3 and 0 < res["emd_ratio"] < 1
    out = tmp_path / "eval.json"
    assert eval_push_model.main(["--seeds", "1", "--only", "sep2_blob1", "--planners", "max_ot",
                                 "--no-alpha", "--json", str(out)]) == 0
    assert out.exists() and "| sep2_blob1 | 30 | max_ot |" in capsys.readouterr().out
    assert bench_planner.main(["--sizes", "10", "--repeats", "1", "--set", "back_offsets_m=0,0.1"]) == 0
    assert "OURS step (back_offsets_m=0,0.1)" in capsys.readouterr().out


def test_a_planner_declares_its_task_and_what_of_its_config_decides_a_result():
    """Planner.set_task is how a planner learns the task's blade rule; result_irrelevant_keys and
    resolved_config say which of its settings cannot change a task's result and what solver=auto is."""
    from planners import Planner

    p = OursPlanner()
    assert not p.grading and p.blade_for is None
    rule = lambda sweep, target: 0.004  # noqa: E731
    p.set_task(True, rule)
    assert p.grading and p.blade_for is rule
    p.set_task(False, rule)                            # a shaping task: no blade rule
    assert not p.grading and p.blade_for is None
    assert Planner.result_irrelevant_keys(False) == () and OursPlanner.result_irrelevant_keys(True) == (
        ("along_walls_m",), ("wall_clearance_m",), ("proxy",), ("gain_overshoot",), ("gain_overlap",),
        ("gain_stall_sweeps",), ("gain_stall_drop",), ("model_pick",), ("model_weights",), ("model_margin",))
    assert OursPlanner.result_irrelevant_keys(False) == (("alpha_minus_grade",), ("carry_through",),
                                                         ("carry_margin_m",))
    node = {"_target_": "planners.OursPlanner", "solver": "auto"}
    assert OursPlanner.resolved_config(node, 625)["solver"] == "pot" and node["solver"] == "auto"  # a copy
    assert OursPlanner.resolved_config(node, 101 * 100)["solver"] == "stencil"
    assert OursPlanner.resolved_config(node, None)["solver"] == "auto"
    assert MaxOTPlanner.resolved_config({"solver": "auto"}, 625) == {"solver": "pot"}
    assert Planner.resolved_config({"solver": "auto"}, 625) == {"solver": "auto"}   # declares no solver key
