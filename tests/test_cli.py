"""The episode CLI and sandsim.episode.run on the push-model world."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from sandsim.episode import ConfigError, METRICS_HEADER, build, run

ROOT = Path(__file__).resolve().parent.parent
CONF = str(ROOT / "conf")
PY = sys.executable


def _cfg(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="config", overrides=["backend=push_model", "progress=false", *overrides])


def _cli(*args, cwd=None, timeout=120):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([PY, "-m", "sandsim", *args], cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_cli_letter_episode(tmp_path):
    out = tmp_path / "run"
    r = _cli("+task=letter", "planner=ours", "backend=push_model", f"hydra.run.dir={out}")
    assert r.returncode == 0, r.stderr
    assert "letter_E ours" in r.stdout and "EMD" in r.stdout
    rows = list(csv.reader(open(out / "metrics.csv")))
    assert rows[0] == METRICS_HEADER
    assert len(rows) == 1 + 1 + 50  # header, row 0 the initial state, one per sweep (letters: 50)
    assert [int(r[0]) for r in rows[1:]] == list(range(51))
    summary = json.loads((out / "summary.json").read_text())
    for key in ("task", "planner", "init", "seed", "backend", "sweeps", "initial_emd_mm", "final_emd_mm", "final_iou"):
        assert key in summary
    assert summary["final_emd_mm"] == pytest.approx(float(rows[-1][1]), rel=1e-6)
    assert summary["final_emd_mm"] < 0.8 * summary["initial_emd_mm"]
    hm = np.load(out / "heightmaps.npz")
    assert set(hm.files) >= {"target", "initial", "final", "resolution_m", "origin_m"}
    assert hm["final"].sum() == pytest.approx(hm["initial"].sum())
    assert float(hm["resolution_m"]) == 0.02
    assert len((out / "steps.jsonl").read_text().splitlines()) == 50
    modes = {f: (out / f).stat().st_mode & 0o777 for f in ("metrics.csv", "summary.json", "heightmaps.npz")}
    assert len(set(modes.values())) == 1, modes  # atomic result files too get the umask's permissions


def test_run_function_overrides(tmp_path):
    cfg = _cfg("+task=gather", "planner=diff_map", "init=uniform", "seed=3", "sweeps=4")
    s = run(cfg, tmp_path)
    assert (s["task"], s["planner"], s["init"], s["seed"], s["sweeps"]) == ("gather", "diff_map", "uniform", 3, 4)
    assert len(list(csv.reader(open(tmp_path / "metrics.csv")))) == 6


@pytest.mark.parametrize("init,expected", [("blob1", 30), ("blob2", 30), ("gaussian", 30), ("blob4", 50), ("uniform", 50)])
def test_default_sweep_counts(init, expected):
    assert build(_cfg("+task=gather", f"init={init}")).sweeps == expected
    assert build(_cfg("+task=letter", f"init={init}")).sweeps == 50
    assert build(_cfg("+task=gather", f"init={init}", "sweeps=7")).sweeps == 7


def test_same_seed_same_run(tmp_path):
    a = run(_cfg("+task=sep2", "sweeps=5", "seed=4"), tmp_path / "a")
    b = run(_cfg("+task=sep2", "sweeps=5", "seed=4"), tmp_path / "b")
    c = run(_cfg("+task=sep2", "sweeps=5", "seed=5"), tmp_path / "c")
    assert a["final_emd_mm"] == b["final_emd_mm"]
    assert a["initial_emd_mm"] != c["initial_emd_mm"]


def test_no_task_explains(tmp_path):
    r = _cli("planner=ours", f"hydra.run.dir={tmp_path / 'x'}")
    assert r.returncode != 0
    assert "+task=" in r.stderr
    for name in ("gather", "sep2", "sep3", "sep4", "letter", "image"):
        assert name in r.stderr


@pytest.mark.parametrize("args,needle", [
    (["+task=nosuch"], "Available options in 'task'"),
    (["+task=gather", "planner=nosuch"], "Available options in 'planner'"),
    (["+task=gather", "init=nosuch"], "Available options in 'init'"),
    (["+task=letter", "task.letter=7"], "A-Z"),
    (["+task=letter", "task.letter=ab"], "A-Z"),
    (["+task=image"], "task.path"),
    (["+task=image", "task.path=/nonexistent/x.png"], "no such file"),
    (["+task=gather", "task.radius_m=-0.1"], "radius_m"),
    (["+task=gather", "sweeps=-3"], "sweeps"),
    (["+task=gather", "volume_m3=-1"], "volume_m3"),
    (["+task=gather", "workspace.resolution_m=-0.02"], "resolution_m"),
    (["+task=gather", "planner.n_samples=0"], "n_samples"),
    (["+task=gather", "planner.solver=magic"], "pot, highs, clarabel"),
])
def test_bad_input_fails_cleanly(tmp_path, args, needle):
    out = tmp_path / "run"
    r = _cli(*args, "backend=push_model", f"hydra.run.dir={out}")
    assert r.returncode != 0
    assert needle in r.stderr + r.stdout
    for f in ("metrics.csv", "summary.json", "heightmaps.npz", "steps.jsonl"):
        assert not (out / f).exists()


def test_image_task_cli(tmp_path):
    mask = np.zeros((20, 20))
    mask[4:16, 8:12] = 1
    np.save(tmp_path / "bar.npy", mask)
    out = tmp_path / "run"
    r = _cli("+task=image", f"task.path={tmp_path / 'bar.npy'}", "sweeps=3", "backend=push_model",
             f"hydra.run.dir={out}")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["sweeps_done"] == 3


def test_target_reached_stops_early(tmp_path):
    from planners.heightmap import HeightMap
    from sandsim.episode import run_episode

    ep = build(_cfg("+task=gather", "sweeps=5"))

    class SameAsCurrent:
        name = "same"
        default_sweeps = None

        def target(self, current, rng):
            return HeightMap(current.heights_m, current.grid)

    ep.task = SameAsCurrent()
    s = run_episode(ep, tmp_path)
    assert s["status"] == "target_reached" and s["sweeps_done"] == 0
    assert s["final_emd_mm"] == pytest.approx(0.0, abs=1e-9)


def test_world_error_keeps_metrics(tmp_path):
    from sandsim.episode import run_episode
    from sandsim.world import WorldError

    ep = build(_cfg("+task=gather", "sweeps=6"))
    real_execute = ep.world.execute
    calls = {"n": 0}

    def failing(sweep):
        calls["n"] += 1
        if calls["n"] == 3:
            raise WorldError("simulated blow-up")
        return real_execute(sweep)

    ep.world.execute = failing
    with pytest.raises(WorldError, match="blow-up"):
        run_episode(ep, tmp_path)
    rows = list(csv.reader(open(tmp_path / "metrics.csv")))
    assert len(rows) == 1 + 3  # header, initial, two sweeps
    assert not (tmp_path / "summary.json").exists()
    assert json.loads((tmp_path / "failed.json").read_text())["status"] == "failed"


def test_unknown_key_lists_valid(tmp_path):
    r = _cli("+task=gather", "planner.alpha=3", "backend=push_model", f"hydra.run.dir={tmp_path / 'r'}")
    assert r.returncode == 2
    assert "planner.alpha" in r.stderr and "alpha_minus" in r.stderr and "alpha_plus" in r.stderr
    r = _cli("+task=gather", "+planner.alpha=3", "backend=push_model", f"hydra.run.dir={tmp_path / 'r'}")
    assert r.returncode == 2 and "valid settings" in r.stderr and "n_samples" in r.stderr
    assert not (tmp_path / "r" / "metrics.csv").exists()
