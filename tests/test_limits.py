"""Large worksites refused before the run (issue 13): the grid cap, the OT solvers' memory, the
simulator's finest map (sandsim.experiment.limits, planners.ot.ot_memory_bytes, sandsim.world.sim.scene)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from planners.heightmap import Grid
from planners.ot import DENSE_BYTES_PER_PAIR, STENCIL_BYTES_PER_ARC, ot_memory_bytes
from sandsim.experiment.episode import ConfigError, build
from sandsim.experiment.limits import MEMORY_ENV, available_memory_bytes

ROOT = Path(__file__).resolve().parent.parent


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=["backend=push_model", "progress=false", *overrides])


def test_memory_formula():
    n = 40_000  # 200 x 200
    assert ot_memory_bytes(n, "pot", "full") == n * n * DENSE_BYTES_PER_PAIR["pot"]
    assert ot_memory_bytes(n, "pot", "excess") == (n // 2) ** 2 * DENSE_BYTES_PER_PAIR["pot"]
    assert ot_memory_bytes(7, "highs", "excess") == 3 * 4 * DENSE_BYTES_PER_PAIR["highs"]
    assert ot_memory_bytes(n, "stencil", "full") == n * 16 * STENCIL_BYTES_PER_ARC
    assert ot_memory_bytes(n, "stencil32", "excess") == n * 32 * STENCIL_BYTES_PER_ARC
    assert ot_memory_bytes(n, "auto", "full") == ot_memory_bytes(n, "stencil", "full")  # auto: stencil above 2500
    assert ot_memory_bytes(625, "auto", "full") == ot_memory_bytes(625, "pot", "full")
    assert ot_memory_bytes(n, "pot", "full") > 8 * n * n  # at least the float64 cost matrix
    with pytest.raises(ValueError, match="unknown OT solver"):
        ot_memory_bytes(n, "magic")


def test_available_memory(monkeypatch):
    monkeypatch.setenv(MEMORY_ENV, "2.5")
    assert available_memory_bytes() == (2_500_000_000, f"{MEMORY_ENV}=2.5")
    monkeypatch.setenv(MEMORY_ENV, "lots")
    with pytest.raises(ValueError, match=MEMORY_ENV):
        available_memory_bytes()
    monkeypatch.delenv(MEMORY_ENV)
    nbytes, source = available_memory_bytes()
    if Path("/proc/meminfo").is_file():
        assert nbytes > 0 and "MemAvailable" in source


def test_dense_solver_on_200_by_200_refused_stencil_accepted(monkeypatch):
    monkeypatch.setenv(MEMORY_ENV, "40")  # the metric (19.2 GB) fits, MAX-OT's dense full plan (76.8 GB) does not
    big = ("+task=level", "workspace.size_m=[2,2]", "workspace.resolution_m=0.01", "volume_m3=4e-3")
    with pytest.raises(ConfigError, match=r"planner.solver=pot \(full mode, dense cost matrix\) needs up to 76.8 GB .*"
                                          r"\(200 x 200 = 40000 cells\), more than the 40 GB available "
                                          rf"\({MEMORY_ENV}=40\): use planner.solver=stencil or auto"):
        build(_cfg(*big, "planner=max_ot", "planner.solver=pot"))
    with pytest.raises(ConfigError, match="planner.solver=highs"):
        build(_cfg(*big, "planner.solver=highs"))
    assert build(_cfg(*big, "planner=max_ot", "planner.solver=stencil")).grid.shape == (200, 200)
    assert build(_cfg(*big, "planner.solver=auto")).grid.shape == (200, 200)
    assert build(_cfg(*big, "planner=ours", "planner.solver=pot")).grid.shape == (200, 200)  # excess mode: 19.2 GB
    monkeypatch.setenv(MEMORY_ENV, "8")  # OURS's exact solve (19.2 GB) no longer fits; the stencil does
    with pytest.raises(ConfigError, match=r"planner.solver=pot \(excess mode"):
        build(_cfg(*big, "planner=ours", "planner.solver=pot"))
    assert build(_cfg(*big, "planner=ours", "planner.solver=stencil")).grid.shape == (200, 200)
    assert build(_cfg(*big, "planner=ours")).grid.shape == (200, 200)  # the shipped solver=auto: the stencil
    # the EMD metric above 50 x 50 is the 32-neighbour stencil: linear in the cells
    metric = ot_memory_bytes(40000, "stencil32", "excess")
    fits = int(40000 * 0.1e9 / metric)
    monkeypatch.setenv(MEMORY_ENV, "0.1")
    with pytest.raises(ConfigError, match=rf"the EMD metric \(stencil32 on the excess and lack maps\) needs up to "
                                          rf".* at most {fits} cells fit: use a coarser workspace.resolution_m"):
        build(_cfg(*big, "planner.solver=stencil"))


def test_memory_refusal_from_the_cli(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1", **{MEMORY_ENV: "40"})
    r = subprocess.run([sys.executable, "-m", "sandsim", "+task=level", "planner=max_ot", "planner.solver=pot",
                        "backend=push_model",
                        "workspace.size_m=[2,2]", "workspace.resolution_m=0.01", f"hydra.run.dir={out}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr[-2000:]
    assert "planner.solver=pot" in lines[0] and "use planner.solver=stencil or auto" in lines[0]
    assert not out.exists()


def test_unused_run_dir_removed_only_when_it_holds_hydras_files(tmp_path):
    from sandsim.__main__ import remove_unused_run_dir

    def made(name, extra=None, log=""):
        d = tmp_path / name
        (d / ".hydra").mkdir(parents=True)
        for f in ("config.yaml", "hydra.yaml", "overrides.yaml"):
            (d / ".hydra" / f).write_text("x: 1\n")
        (d / "__main__.log").write_text(log)
        if extra:
            (d / extra).write_text("{}")
        return d

    assert remove_unused_run_dir(made("fresh"), "__main__") and not (tmp_path / "fresh").exists()
    assert not remove_unused_run_dir(made("old", extra="summary.json"), "__main__")
    assert (tmp_path / "old" / "summary.json").is_file() and (tmp_path / "old" / ".hydra").is_dir()
    assert not remove_unused_run_dir(made("logged", log="a warning\n"), "__main__")
    assert (tmp_path / "logged").is_dir()
    assert not remove_unused_run_dir(tmp_path / "missing", "__main__")


def test_sim_finest_resolution():
    from sandsim.world.sim.camera import DepthCamera
    from sandsim.world.sim.materials import load_material
    from sandsim.world.sim.scene import check_resolution, min_resolution_m

    sand = load_material("sand")
    one_m = Grid.for_workspace((1.0, 1.0), 0.02)
    cam = DepthCamera((0.5, 0.5), view_m=1.2)  # the default camera over a 1 m table: 3.75 mm pixels
    assert cam.pixel_m == pytest.approx(0.00375)
    assert min_resolution_m(sand, cam) == pytest.approx(0.01)  # 2 diameters of 5 mm
    check_resolution(one_m, sand, cam)
    check_resolution(Grid.for_workspace((1.0, 1.0), 0.01), sand, cam)
    with pytest.raises(ValueError, match=r"workspace.resolution_m=0.005 .*\(radius_m=0.0025.* smallest allowed "
                                         r"workspace.resolution_m is 0.01"):
        check_resolution(Grid.for_workspace((1.0, 1.0), 0.005), sand, cam)
    coarse_cam = DepthCamera((0.5, 0.5), view_m=1.2, width_px=100, height_px=100)  # 12 mm pixels
    with pytest.raises(ValueError, match=r"backend.camera.width_px=100: 0.024 m\); the smallest allowed "
                                         r"workspace.resolution_m is 0.024"):
        check_resolution(one_m, sand, coarse_cam)
    with pytest.raises(ValueError, match="not the whole workspace"):
        check_resolution(one_m, sand, DepthCamera((0.25, 0.25), view_m=0.6))  # the 0.5 m table's camera
