"""Wall-hugging candidates and candidates scored as executed (planners.walls, issue 25)."""

import numpy as np
import pytest

from planners.heightmap import Grid, HeightMap, Sweep, keep_blade_inside
from planners.push_model import push
from planners.walls import executed, footprint_gaps_m, wall_hugging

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
