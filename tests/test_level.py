"""The levelling / grading task (issue 13): volume kept, plane and slope, region, grading metrics."""

import numpy as np
import pytest

from planners.heightmap import Grid, HeightMap
from planners.metrics import grade_errors
from sandsim.tasks.inits import InitialDistribution
from sandsim.tasks import Level

GRID = Grid.for_workspace((1.0, 1.0), 0.02)


def start():
    return InitialDistribution(name="blob4", seed=0, workspace_m=GRID.extent_m).heightmap(GRID, 1e-2)


def test_level_plane_holds_the_observed_volume():
    cur = start()
    tgt = Level().target(cur, np.random.default_rng(0))
    assert tgt.volume_m3 == pytest.approx(cur.volume_m3, rel=1e-12)
    np.testing.assert_allclose(tgt.heights_m, cur.volume_m3 / 1.0)  # 1 m^2: mean height = volume


@pytest.mark.parametrize("direction_deg", [0.0, 90.0, 30.0, 225.0])
def test_slope_rises_along_its_direction_and_keeps_the_volume(direction_deg):
    cur = start()
    task = Level(slope_deg=0.5, direction_deg=direction_deg)
    h = task.target(cur, np.random.default_rng(0)).heights_m
    assert h.sum() * GRID.cell_area_m2 == pytest.approx(cur.volume_m3, rel=1e-12)
    d = np.deg2rad(direction_deg)
    xy = GRID.centres_m()
    u = xy @ np.array([np.cos(d), np.sin(d)])
    slope = np.polyfit(u, h.ravel(), 1)[0]
    assert slope == pytest.approx(np.tan(np.deg2rad(0.5)), rel=1e-9)


def test_region_is_levelled_and_the_rest_cleared():
    cur = start()
    task = Level(region_m=[0.2, 0.6, 0.1, 0.5])
    h = task.target(cur, np.random.default_rng(0)).heights_m
    xs, ys = GRID.axes_m()
    inside = (xs[:, None] >= 0.2) & (xs[:, None] <= 0.6) & (ys[None, :] >= 0.1) & (ys[None, :] <= 0.5)
    assert np.all(h[~inside] == 0) and np.ptp(h[inside]) < 1e-15
    assert h.sum() * GRID.cell_area_m2 == pytest.approx(cur.volume_m3, rel=1e-12)


def test_bad_level_settings_are_refused_naming_the_setting():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="task.region_m=.*leaves the workspace"):
        Level(region_m=[0.0, 1.2, 0.0, 1.0]).check(GRID, rng)
    with pytest.raises(ValueError, match="task.region_m must be"):
        Level(region_m=[0.5, 0.2, 0.0, 1.0])
    with pytest.raises(ValueError, match="task.region_m=.*holds no cell centre"):
        Level(region_m=[0.0, 0.005, 0.0, 1.0]).check(GRID, rng)
    with pytest.raises(ValueError, match="task.slope_deg must lie"):
        Level(slope_deg=90)
    # 1 litre over 1 m^2 is 1 mm deep: a 1 degree slope over 1 m drops 8.7 mm at the low edge.
    with pytest.raises(ValueError, match=r"task.slope_deg=1.0 drives the plane .* below the table.* at most 0.1"):
        Level(slope_deg=1.0, volume_m3=1e-3).check(GRID, rng)
    Level(slope_deg=0.1, volume_m3=1e-3).check(GRID, rng)


def test_grading_metrics():
    a = np.zeros(GRID.shape)
    b = np.zeros(GRID.shape)
    a[0, 0], a[1, 0] = 0.03, 0.005
    ga = grade_errors(HeightMap(a, GRID), HeightMap(b, GRID), tolerance_m=0.01)
    assert ga["max_abs_mm"] == pytest.approx(30.0)
    assert ga["rms_mm"] == pytest.approx(1000 * np.sqrt((0.03**2 + 0.005**2) / GRID.n_cells))
    assert ga["within_tol"] == pytest.approx(1 - 1 / GRID.n_cells)
    assert grade_errors(HeightMap(b, GRID), HeightMap(b, GRID)) == {"rms_mm": 0.0, "max_abs_mm": 0.0, "within_tol": 1.0}
    with pytest.raises(ValueError, match="tolerance_m"):
        grade_errors(HeightMap(a, GRID), HeightMap(b, GRID), tolerance_m=0)


def test_level_benchmark_runs(capsys):
    """benchmarks/levelling/bench_level.py end to end on one sweep, in both worlds."""
    from benchmarks.levelling.bench_level import main

    for extra in ([], ["--repose-deg", "32"]):
        assert main(["--seeds", "0", "--inits", "blob4", "--planners", "ours", "--sweeps", "1", *extra]) == 0
        assert "| blob4 | ours | 1 | 1 |" in capsys.readouterr().out


def _sweep(start, end, **kw):
    from planners.heightmap import Sweep

    return Sweep(np.asarray(start, float), np.asarray(end, float), **kw)


def test_level_holds_the_blade_at_the_plane_and_shaping_tasks_at_the_table():
    from sandsim.tasks import Gather

    cur = start()
    tgt = Level().target(cur, np.random.default_rng(0))
    sweep = _sweep([0.2, 0.5], [0.6, 0.5])
    assert Level().grades and Level().blade_height_m(sweep, tgt) == pytest.approx(cur.volume_m3)  # 1 m^2
    assert Level(blade="table").blade_height_m(sweep, tgt) == 0.0 and not Level(blade="table").grades
    assert Gather().blade_height_m(sweep, tgt) == 0.0 and not Gather().grades
    # a patch that leaves the levelled region reaches its empty outside: the blade scrapes to the table
    region = Level(region_m=[0.2, 0.6, 0.1, 0.5])
    rt = region.target(cur, np.random.default_rng(0))
    assert region.blade_height_m(_sweep([0.3, 0.3], [0.5, 0.3]), rt) > 0
    assert region.blade_height_m(_sweep([0.3, 0.3], [0.8, 0.3]), rt) == 0.0
    # on a slope the blade follows the lowest target cell it passes
    sloped = Level(slope_deg=0.2, direction_deg=0.0)
    st = sloped.target(cur, np.random.default_rng(0))
    inside = sweep.in_patch(GRID.centres_m())
    assert sloped.blade_height_m(sweep, st) == pytest.approx(st.heights_m.ravel()[inside].min())
    with pytest.raises(ValueError, match="task.blade='up' .*valid: grade, table"):
        Level(blade="up")


def test_grading_push_cuts_above_the_blade_fills_below_and_conserves_volume():
    from planners.push_model import push

    grid = Grid.for_workspace((0.5, 0.5), 0.02)
    h = np.zeros(grid.shape)
    h[5, 10:14] = 0.02   # a ridge across the sweep's lane at x = 0.11 m, 2 cm high
    h[8:12, 10:14] = 0.0  # a hole downstream (already empty) ...
    h[14:, 10:14] = 0.004  # ... and a 4 mm layer beyond it
    m = HeightMap(h, grid)
    sweep = _sweep([0.1, 0.24], [0.4, 0.24], width_m=0.07, blade_height_m=0.004)
    out = push(m, sweep).heights_m
    assert out.sum() == pytest.approx(h.sum(), rel=1e-12)
    # the ridge is cut to the blade; its 16 mm a lane fill the next four empty cells to the edge
    # (4 mm each), the fifth stays empty, the 4 mm layer beyond is untouched and nothing is left over
    np.testing.assert_allclose(out[5:10, 10:14], 0.004)
    assert np.all(out[10:14, 10:14] == 0.0)
    np.testing.assert_allclose(out[14:, 10:14], 0.004)
    # a ridge with more than the hole takes: the rest lands at the end line (x = 0.40 m: row 20)
    h2 = h.copy()
    h2[5, 10:14] = 0.05
    out2 = push(HeightMap(h2, grid), sweep).heights_m
    assert out2.sum() == pytest.approx(h2.sum(), rel=1e-12)
    np.testing.assert_allclose(out2[5:20, 10:14], 0.004)
    np.testing.assert_allclose(out2[20, 10:14], 0.004 + (0.046 - 8 * 0.004))
    # the same sweep at the table (blade 0) is the paper's push; a vanishing blade height gives it too
    table = push(m, _sweep([0.1, 0.24], [0.4, 0.24], width_m=0.07)).heights_m
    almost = push(m, _sweep([0.1, 0.24], [0.4, 0.24], width_m=0.07, blade_height_m=1e-15)).heights_m
    np.testing.assert_allclose(almost, table, atol=1e-12)
    with pytest.raises(ValueError, match="blade_height_m must be a non-negative"):
        _sweep([0.1, 0.24], [0.4, 0.24], blade_height_m=-0.001)


def test_level_episode_grades_scales_the_budget_with_the_area_and_lowers_ours_overshoot_weight(tmp_path):
    import json

    from benchmarks.comparison.eval_push_model import compose
    from sandsim.experiment.episode import build, run_episode

    overrides = ["+task=level", "init=blob4", "planner=ours", "backend=push_model", "progress=false",
                 "workspace.size_m=[1.0,1.0]", "workspace.resolution_m=0.02", "volume_m3=4e-3"]
    ep = build(compose(overrides))
    assert ep.sweeps == 200                      # blob4's 50 sweeps per 0.25 m^2, over 1 m^2
    assert ep.planner.grading and ep.planner.alpha_minus_grade == 1.0
    assert build(compose(["+task=gather", "init=blob4", "backend=push_model"])).sweeps == 50
    assert not build(compose(["+task=level", "init=blob4", "backend=push_model", "task.blade=table"])).planner.grading
    ep = build(compose([*overrides, "sweeps=3"]))
    summary = run_episode(ep, tmp_path)
    assert summary["sweeps_done"] == 3
    steps = [json.loads(line) for line in open(tmp_path / "steps.jsonl")]
    assert all(s["sweep"]["blade_height_m"] == pytest.approx(4e-3) for s in steps)  # 4 litres over 1 m^2


def test_grading_sweep_raises_the_simulated_and_the_robot_blade():
    from hardware.errors import PlanningError
    from hardware.path import SweepGeometry, cartesian_segments
    from sandsim.world.sim.scene import SpatulaParams, sweep_tool_path

    sweep = _sweep([0.1, 0.2], [0.3, 0.2], blade_height_m=0.005)
    sp = SpatulaParams()
    _, pos, _ = sweep_tool_path(sweep, sp, top_z_m=0.05)
    assert pos[1, 2] == pytest.approx(sp.clearance_m + 0.005) and pos[2, 2] == pytest.approx(sp.clearance_m + 0.005)
    geom = SweepGeometry()
    segs = cartesian_segments(sweep, geom, 0.0, 0.1, 0.2)
    sweep_seg = next(s for s in segs if s.name == "sweep")
    assert np.allclose(sweep_seg.poses[:, 2, 3], geom.sweep_height_m + 0.005)
    with pytest.raises(PlanningError, match="blade_height_m=.*clearance_height_m"):
        cartesian_segments(_sweep([0.1, 0.2], [0.3, 0.2], blade_height_m=1.0), geom, 0.0, 0.1, 0.2)


def test_ours_carries_a_grading_sweep_on_while_the_predicted_error_falls():
    """A 2 cm ridge before a long run of cells below the plane: the transport map's short edges end
    the sweep where the grading push model piles the load on one cell; carry-through runs the blade on
    until the load has filled the low cells, and only while grading."""
    from planners import OursPlanner
    from planners.push_model import push

    grid = Grid.for_workspace((0.5, 0.5), 0.02)
    level = 0.004
    h = np.full(grid.shape, level)
    h[3:5, 10:14] = 0.02            # a ridge ...
    h[5:15, 10:14] = 0.0            # ... and a trench downstream of it
    h *= 0.004 * grid.n_cells / h.sum()
    cur = HeightMap(h, grid)
    tgt = Level().target(cur, np.random.default_rng(0))
    task = Level()

    def planner(**kw):
        p = OursPlanner(back_offsets_m=[0.0], **kw)
        p.set_task(True, task.blade_height_m)
        return p

    def sq_error(sweep):
        return float(np.sum((push(cur, task.grade(sweep, tgt)).heights_m - tgt.heights_m) ** 2))

    plain = planner(carry_through=False)(cur, tgt, np.random.default_rng(0))
    carried = planner()(cur, tgt, np.random.default_rng(0))
    assert np.array_equal(carried.start_m, plain.start_m)
    assert carried.length_m > plain.length_m + grid.resolution_m / 2 and carried.meta["carried_m"] > 0
    np.testing.assert_allclose(carried.direction, plain.direction, atol=1e-12)
    assert sq_error(carried) < sq_error(plain)
    # no carrying when the sweeps do not grade (the shaping tasks)
    shaping = OursPlanner(back_offsets_m=[0.0])(cur, tgt, np.random.default_rng(0))
    assert shaping == OursPlanner(back_offsets_m=[0.0], carry_through=False)(cur, tgt, np.random.default_rng(0))
    assert "carried_m" not in shaping.meta
    with pytest.raises(ValueError, match="planner.carry_through must be true or false"):
        OursPlanner(carry_through="yes")
    with pytest.raises(ValueError, match="planner.carry_margin_m must be a non-negative distance"):
        OursPlanner(carry_margin_m=-0.01)
    # the margin: a carried sweep ends at least carry_margin_m inside the workspace
    far = planner(carry_margin_m=0.2)(cur, tgt, np.random.default_rng(0))
    assert far.length_m <= carried.length_m and np.all(far.end_m >= 0.2 - 1e-9) and np.all(far.end_m <= 0.3 + 1e-9)


def test_level_benchmark_loop_makes_the_episodes_sweeps():
    """benchmarks/levelling/bench_level.py --loop (the push-model world without per-sweep metrics) ends
    where the episode does."""
    from benchmarks.levelling.bench_level import run_one, run_slumping

    for planner in ("ours", "diff_map"):
        a = run_one("gaussian", planner, 1, 4e-3, 6, [])
        b = run_slumping("gaussian", planner, 1, 4e-3, 6, [], None)
        assert b["sweeps_done"] == a["sweeps_done"] == 6
        for key in ("final_rms_mm", "final_max_abs_mm", "final_within_tol", "final_emd_mm"):
            assert b[key] == pytest.approx(a[key], rel=1e-9, abs=1e-9), (planner, key)
