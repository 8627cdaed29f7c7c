"""The paper's forward push model on height maps (Sec. III-E): mass conserved, material in the
patch moves to the sweep's end line, material outside the patch untouched."""

import numpy as np
import pytest

from planners.heightmap import Grid, HeightMap, Sweep
from planners.push_model import predicted_ends_m, push


def cell_xy(grid: Grid, i: int, j: int) -> np.ndarray:
    return np.array(grid.origin_m) + (np.array([i, j]) + 0.5) * grid.resolution_m


def test_mass_is_conserved(grid, rng):
    h = HeightMap(rng.random(grid.shape) * 0.01, grid)
    for _ in range(20):
        a, b = rng.uniform(0, 0.5, 2), rng.uniform(0, 0.5, 2)
        h2 = push(h, Sweep(a, b))
        assert h2.volume_m3 == pytest.approx(h.volume_m3, rel=1e-12)
        h = h2


def test_material_moves_along_the_sweep_keeping_its_lateral_offset(grid):
    h = np.zeros(grid.shape)
    h[3:6, 10:13] = 0.01  # a 3 x 3 block, x in cells 3..5, y in cells 10..12
    start, end = cell_xy(grid, 3, 11), cell_xy(grid, 15, 11)  # along +x through the block's middle row
    out = push(HeightMap(h, grid), Sweep(start, end, 0.07)).heights_m
    # The 7 cm blade covers rows 10..12 (lateral offsets 0, +-2 cm); each row ends at x cell 15.
    expected = np.zeros(grid.shape)
    expected[15, 10:13] = 0.03
    np.testing.assert_allclose(out, expected)


def test_keep_lateral_false_sends_everything_to_the_end_point(grid):
    h = np.zeros(grid.shape)
    h[3:6, 9:16] = 0.01
    start, end = cell_xy(grid, 4, 11), cell_xy(grid, 4, 20)  # along +y
    out = push(HeightMap(h, grid), Sweep(start, end, 0.07), keep_lateral=False).heights_m
    expected = np.zeros(grid.shape)
    expected[3:6, 9:11] = 0.01   # behind the blade's start: not in the patch
    expected[4, 20] = 3 * 5 * 0.01
    np.testing.assert_allclose(out, expected)


def test_material_outside_the_patch_is_untouched(grid, rng):
    h = rng.random(grid.shape) * 0.01
    sweep = Sweep((0.11, 0.13), (0.37, 0.31), 0.07)
    out = push(HeightMap(h, grid), sweep).heights_m
    xy = grid.centres_m()
    inside = sweep.in_patch(xy).reshape(grid.shape)
    ends = predicted_ends_m(xy[inside.ravel()], sweep)
    ei, ej = grid.cell_index(ends)
    receiving = np.zeros(grid.shape, bool)
    receiving[ei, ej] = True
    untouched = ~inside & ~receiving
    assert untouched.sum() > 500
    np.testing.assert_array_equal(out[untouched], h[untouched])
    # Patch cells that receive nothing are emptied; the moved mass arrives at the receiving cells.
    np.testing.assert_array_equal(out[inside & ~receiving], 0.0)
    assert out[receiving].sum() == pytest.approx(h[inside].sum() + h[receiving & ~inside].sum(), rel=1e-12)


def test_predicted_ends_lie_on_the_end_line():
    sweep = Sweep((0.1, 0.1), (0.3, 0.25), 0.07)
    pts = np.array([[0.12, 0.11], [0.2, 0.2], [0.18, 0.14]])
    ends = predicted_ends_m(pts, sweep)
    s, lat = sweep.patch_coordinates(ends)
    np.testing.assert_allclose(s, sweep.length_m)                    # on the end line
    np.testing.assert_allclose(lat, sweep.patch_coordinates(pts)[1])  # lateral offset kept
    np.testing.assert_allclose(predicted_ends_m(pts, sweep, keep_lateral=False), np.tile(sweep.end_m, (3, 1)))


def test_walls_keep_material_on_the_grid(grid):
    h = np.zeros(grid.shape)
    h[20:23, 5] = 0.01
    # Ends at the wall x = 0.5 m with the outer cells' predicted ends beyond the grid on a slant.
    sweep = Sweep(cell_xy(grid, 20, 5), (0.5, 0.2), 0.07)
    out = push(HeightMap(h, grid), sweep)
    assert out.volume_m3 == pytest.approx(HeightMap(h, grid).volume_m3, rel=1e-12)
    assert out.heights_m[:20].sum() == 0.0


def test_zero_length_and_empty_sweeps_change_nothing(grid, rng):
    h = HeightMap(rng.random(grid.shape) * 0.01, grid)
    assert push(h, Sweep((0.2, 0.2), (0.2, 0.2))) is h
    sparse = np.zeros(grid.shape)
    sparse[0, 0] = 0.01
    hm = HeightMap(sparse, grid)
    np.testing.assert_array_equal(push(hm, Sweep((0.3, 0.3), (0.45, 0.45))).heights_m, sparse)


def test_push_model_world_applies_the_same_model(grid, rng):
    from sandsim.world.backends.push_model import PushModelWorld

    world = PushModelWorld(grid, 1e-3)
    h = HeightMap(rng.random(grid.shape) * 0.01, grid)
    world.set_heightmap(h)
    sweep = Sweep((0.05, 0.4), (0.3, 0.2))
    info = world.execute(sweep)
    assert info["lost_volume_m3"] == 0.0
    np.testing.assert_array_equal(world.observe().heights_m, push(h, sweep).heights_m)
