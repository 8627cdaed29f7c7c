"""The levelling / grading task (issue 13): volume kept, plane and slope, region, grading metrics."""

import numpy as np
import pytest

from planners.heightmap import Grid, HeightMap
from planners.metrics import grade_errors
from sandsim.inits import InitialDistribution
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
    """benchmarks/bench_level.py end to end on one sweep, in both worlds."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_level.py"
    spec = importlib.util.spec_from_file_location("_bench_level", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for extra in ([], ["--repose-deg", "32"]):
        assert mod.main(["--seeds", "0", "--inits", "blob4", "--planners", "ours", "--sweeps", "1", *extra]) == 0
        assert "| blob4 | ours | 1 | 1 |" in capsys.readouterr().out
