"""Episode metrics: EMD in millimetres and IoU of occupancy masks at the documented threshold."""

import numpy as np
import pytest

from planners.heightmap import EmptyHeightMapError, Grid, HeightMap
from planners.metrics import DEFAULT_IOU_THRESHOLD_M, emd_mm, iou
from planners.ot import emd_m


def test_emd_is_w1_in_millimetres(grid):
    a = np.zeros(grid.shape)
    a[3:6, 4:7] = 0.01
    b = np.roll(a, 4, axis=0)  # 4 cells = 80 mm along x
    ha, hb = HeightMap(a, grid), HeightMap(b, grid)
    assert emd_mm(ha, hb) == pytest.approx(80.0, rel=1e-9)
    assert emd_mm(ha, hb) == pytest.approx(1000.0 * emd_m(ha, hb), rel=1e-12)
    assert emd_mm(ha, ha) == 0.0


def test_emd_of_a_point_mass_between_cells(grid):
    """All mass in one cell against all mass in another: W1 = the distance between the centres."""
    a, b = np.zeros(grid.shape), np.zeros(grid.shape)
    a[2, 3] = 0.05
    b[5, 7] = 0.001  # volumes differ: the maps are normalised first
    assert emd_mm(HeightMap(a, grid), HeightMap(b, grid)) == pytest.approx(1000 * 0.02 * 5.0, rel=1e-9)


def test_emd_needs_material(grid):
    a = np.zeros(grid.shape)
    a[1, 1] = 0.01
    with pytest.raises(EmptyHeightMapError):
        emd_mm(grid.zeros(), HeightMap(a, grid))


def test_iou_threshold_is_strict_and_documented():
    assert DEFAULT_IOU_THRESHOLD_M == 0.002
    grid = Grid((4, 1), 0.02)
    cur = HeightMap(np.array([[0.0], [0.002], [0.0021], [0.05]]), grid)
    tgt = HeightMap(np.array([[0.0], [0.01], [0.01], [0.0]]), grid)
    # occupied (h > 2 mm): current {2, 3}, target {1, 2} -> intersection {2}, union {1, 2, 3}
    assert iou(cur, tgt) == pytest.approx(1 / 3)
    # with a 1 mm threshold the 2 mm cell counts: current {1, 2, 3}
    assert iou(cur, tgt, threshold_m=0.001) == pytest.approx(2 / 3)
    # a threshold above every height leaves both masks empty: by definition 1
    assert iou(cur, tgt, threshold_m=1.0) == 1.0


def test_iou_edge_cases(grid):
    a, b = np.zeros(grid.shape), np.zeros(grid.shape)
    a[:5] = 0.01
    b[10:] = 0.01
    ha, hb = HeightMap(a, grid), HeightMap(b, grid)
    assert iou(ha, ha) == 1.0
    assert iou(ha, hb) == 0.0
    assert iou(grid.zeros(), grid.zeros()) == 1.0
    assert iou(grid.zeros(), ha) == 0.0
    with pytest.raises(ValueError, match="non-negative"):
        iou(ha, hb, threshold_m=-0.001)
    with pytest.raises(ValueError, match="different grids"):
        iou(ha, HeightMap(np.zeros((3, 3)), Grid((3, 3), 0.02)))


def test_emd_metric_exact_up_to_50_by_50_and_the_stencil_above():
    from planners.metrics import METRIC_EXACT_MAX_CELLS, metric_solver
    from planners.ot import STENCIL_WORST_CASE_ERROR

    assert metric_solver(METRIC_EXACT_MAX_CELLS) == "pot" and metric_solver(METRIC_EXACT_MAX_CELLS + 1) == "stencil32"
    rng = np.random.default_rng(2)
    grid = Grid((60, 55), 0.01)
    a, b = (HeightMap(rng.random(grid.shape) * (rng.random(grid.shape) > 0.3) * 0.01, grid) for _ in range(2))
    exact, default = emd_mm(a, b, solver="pot"), emd_mm(a, b)
    assert default == emd_mm(a, b, solver="stencil32")
    assert exact <= default <= exact * (1 + STENCIL_WORST_CASE_ERROR[32])
