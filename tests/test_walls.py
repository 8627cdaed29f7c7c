"""The wall rule (planners.walls, issue 25), the clearances, and the variants tried (benchmarks/headroom)."""

import numpy as np
import pytest

from planners.heightmap import Grid, HeightMap, Sweep, keep_blade_inside
from planners.push_model import push
from benchmarks.headroom.variants import executed, wall_hugging
from planners.walls import footprint_gaps_m

WALLS = (0.0, 0.5, 0.0, 0.5)
W = 0.07


def test_gaps_of_a_sweep_beside_a_wall():
    s, e = np.array([[0.1, 0.06]]), np.array([[0.4, 0.06]])
    g = footprint_gaps_m(s, e, W, WALLS)[0]
    assert g == pytest.approx([0.1, 0.1, 0.06 - W / 2, 0.5 - 0.06 - W / 2])


def test_hugging_moves_the_side_to_the_clearance_and_stays_inside():
    s, e = np.array([[0.1, 0.06], [0.1, 0.25]]), np.array([[0.4, 0.07], [0.4, 0.25]])
    hs, he = wall_hugging(s, e, W, WALLS, snap_m=0.04, clearance_m=0.002)
    assert len(hs) == 1                                    # only the one beside the y = 0 wall
    g = footprint_gaps_m(hs, he, W, WALLS)[0]
    assert g[2] == pytest.approx(0.002)
    assert np.all(g >= 0.002 - 1e-12)
    assert np.allclose(he - hs, e[0] - s[0])               # the same sweep, moved sideways


def test_no_hugging_for_a_sweep_straight_at_a_wall():
    s, e = np.array([[0.02, 0.25]]), np.array([[0.3, 0.25]])  # starts at x = 0, runs across
    g = footprint_gaps_m(np.array([[0.25, 0.1]]), np.array([[0.25, 0.4]]), W, WALLS)
    assert g[0][0] > 0.04                                  # far from the side walls: nothing to hug
    hs, _ = wall_hugging(s, e, W, WALLS, snap_m=0.04, clearance_m=0.002)
    assert len(hs) == 0


def test_executed_is_keep_blade_inside():
    s, e = np.array([[0.48, 0.49], [0.2, 0.2]]), np.array([[0.1, 0.49], [0.3, 0.3]])
    xs, xe = executed(s, e, W, WALLS, 0.002, 0.01)
    for k in range(2):
        a, b = keep_blade_inside(s[k], e[k], W, WALLS, 0.002, face_keep_off_m=0.01)
        assert np.array_equal(xs[k], a) and np.array_equal(xe[k], b)
    assert np.array_equal(xs[1], s[1]) and np.array_equal(xe[1], e[1])  # away from the walls: unchanged


def test_face_clearance_only_toward_the_wall_ahead():
    # along +x toward the x = 0.5 wall, beside the y = 0 wall
    a, b = keep_blade_inside([0.0, 0.0], [0.5, 0.0], W, WALLS, 0.002, face_keep_off_m=0.01)
    assert a[0] == pytest.approx(0.002)                    # behind: the small clearance
    assert b[0] == pytest.approx(0.5 - 0.01)               # ahead: the face clearance
    assert a[1] == pytest.approx(W / 2 + 0.002) == b[1]   # beside: the small clearance
    same = keep_blade_inside([0.0, 0.0], [0.5, 0.0], W, WALLS, 0.01)
    assert np.array_equal(same[0], keep_blade_inside([0.0, 0.0], [0.5, 0.0], W, WALLS, 0.01, face_keep_off_m=0.01)[0])


def test_hugging_collects_what_a_wall_holds_on_the_push_model():
    """Material in the ring along the y = 0 wall: the hugging variant of a sweep that runs beside the
    wall 3 cm off it carries the ring's material; the original leaves it."""
    grid = Grid((25, 25), 0.02)
    h = np.zeros((25, 25))
    h[:, 0] = 0.004                         # a line of material in the cells along y = 0 (index 1 is y)
    hm = HeightMap(h, grid)
    s, e = np.array([[0.05, 0.03 + W / 2]]), np.array([[0.45, 0.03 + W / 2]])
    hs, he = wall_hugging(s, e, W, WALLS, snap_m=0.04, clearance_m=0.002)
    assert len(hs) == 1
    left = push(hm, Sweep(s[0], e[0], W)).heights_m[2:20, 0].sum()
    hugged = push(hm, Sweep(hs[0], he[0], W)).heights_m[2:20, 0].sum()
    assert left == pytest.approx(h[2:20, 0].sum())
    assert hugged < 0.1 * left


def test_along_walls_turns_a_sweep_leaving_a_wall_parallel_to_it():
    from planners.walls import along_walls
    s = np.array([[0.034, 0.0], [0.25, 0.25], [0.034, 0.0]])
    e = np.array([[0.082, 0.267], [0.3, 0.4], [0.3, 0.05]])   # along x = 0; far from the walls; along y = 0
    ts, te = along_walls(s, e, W, WALLS, 0.03, 0.002, 0.8)
    assert ts[0, 0] == te[0, 0] == pytest.approx(W / 2 + 0.002)   # parallel to x = 0, its side at 2 mm
    assert ts[0, 1] == 0.0 and te[0, 1] == 0.267
    assert np.array_equal(ts[1], s[1]) and np.array_equal(te[1], e[1])
    assert ts[2, 1] == te[2, 1] == pytest.approx(W / 2 + 0.002)   # parallel to y = 0
    assert ts[2, 0] == s[2, 0] and te[2, 0] == e[2, 0]
    steep = along_walls(np.array([[0.034, 0.0]]), np.array([[0.2, 0.166]]), W, WALLS, 0.03, 0.002, 0.8)
    assert np.array_equal(steep[0], [[0.034, 0.0]])              # 45 deg: along neither wall (37 deg)
    assert np.array_equal(steep[1], [[0.2, 0.166]])


def test_ours_wall_rule_and_its_default_off():
    from planners.ot import transport_plan
    from planners.ours import OursPlanner
    grid = Grid((25, 25), 0.02)
    h = np.zeros((25, 25))
    h[:, 0] = 0.004                       # material along y = 0
    t = np.zeros((25, 25))
    t[10:15, 10:15] = 0.01
    cur, tgt = HeightMap(h, grid), HeightMap(t, grid)
    plan = transport_plan(cur, tgt, solver="pot", mode="excess")
    off = OursPlanner(back_offsets_m=(0.0, 0.04), ot_mode="excess", solver="pot")
    on = OursPlanner(back_offsets_m=(0.0, 0.04), ot_mode="excess", solver="pot", along_walls_m=0.03)
    s0, e0 = off.candidates(plan, 0.02, np.random.default_rng(0), grid.extent_m)
    s1, e1 = on.candidates(plan, 0.02, np.random.default_rng(0), grid.extent_m)
    assert s0.shape == s1.shape
    assert not np.array_equal(s0, s1)    # some start beside the y = 0 wall and run along it
    moved = np.any(s0 != s1, axis=1)
    gaps = footprint_gaps_m(s1[moved], e1[moved], W, WALLS)
    assert np.isclose(gaps, 0.002).any(axis=1).all()   # the turned ones run with a side 2 mm off a wall
    with pytest.raises(ValueError, match="planner.along_walls_m"):
        OursPlanner(along_walls_m=float("nan"))


def test_a_stored_run_without_the_wall_settings_is_the_same_run():
    from sandsim.experiment.config_compare import comparable_config
    new = {"planner": {"_target_": "planners.OursPlanner", "name": "ours", "along_walls_m": 0.0,
                       "wall_clearance_m": 0.002},
           "backend": {"spatula": {"speed_mps": 0.25, "wall_clearance_m": None, "wall_face_clearance_m": None}}}
    old = {"planner": {"_target_": "planners.OursPlanner", "name": "ours"}, "backend": {"spatula": {"speed_mps": 0.25}}}
    assert comparable_config(new) == comparable_config(old)
    new["backend"]["spatula"]["wall_clearance_m"] = 0.002
    assert comparable_config(new) != comparable_config(old)


def test_the_overrides_that_re_run_a_run_stored_before_the_wall_settings():
    from sandsim.experiment.config_compare import reproducing_overrides
    old = {"planner": {"_target_": "planners.OursPlanner", "name": "ours"}, "backend": {"spatula": {"speed_mps": 0.25}}}
    assert reproducing_overrides(old) == ["backend.spatula.wall_clearance_m=null",
                                          "backend.spatula.wall_face_clearance_m=null",
                                          "planner.along_walls_m=0.0", "planner.wall_clearance_m=0.002",
                                          'planner.proxy="paper"', "planner.gain_overshoot=0.0",
                                          "planner.gain_overlap=1.0", "planner.gain_stall_sweeps=0",
                                          "planner.gain_stall_drop=0.05", "planner.model_pick=0",
                                          "planner.model_margin=0.0"]
    flat_lookahead = {"planner": {"_target_": "planners.LookaheadPlanner", "alpha_plus": 1.0, "n_samples": 10}}
    assert reproducing_overrides(flat_lookahead) == ["planner.ours.along_walls_m=0.0",
                                                     "planner.ours.wall_clearance_m=0.002",
                                                     'planner.ours.proxy="paper"', "planner.ours.gain_overshoot=0.0",
                                                     "planner.ours.gain_overlap=1.0",
                                                     "planner.ours.gain_stall_sweeps=0",
                                                     "planner.ours.gain_stall_drop=0.05",
                                                     "planner.ours.model_pick=0", "planner.ours.model_margin=0.0"]
    new = {"planner": {"_target_": "planners.OursPlanner", "along_walls_m": 0.03, "wall_clearance_m": 0.002,
                       "proxy": "paper", "gain_overshoot": 0.0, "gain_overlap": 1.0, "gain_stall_sweeps": 0,
                       "gain_stall_drop": 0.05, "model_pick": 0, "model_margin": 0.0},
           "backend": {"spatula": {"wall_clearance_m": 0.002, "wall_face_clearance_m": None}}}
    assert reproducing_overrides(new) == []
    assert reproducing_overrides({"planner": {"_target_": "planners.MaxOTPlanner"}, "backend": {}}) == []
