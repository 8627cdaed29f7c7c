"""Sweep-level checkpoints (issue 28): an interrupted episode resumes to the bits of an uninterrupted one."""

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from sandsim.experiment.episode import EpisodeCallback, build, run_episode

ROOT = Path(__file__).resolve().parent.parent
PUSH = ["+task=letter", "planner=ours", "backend=push_model", "progress=false", "rerun.enabled=false", "sweeps=10"]


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def _record(out: Path) -> dict:
    """What must be bit-identical: metrics.csv and steps.jsonl without their timings, the maps, and
    the summary's results."""
    rows = (out / "metrics.csv").read_text().splitlines()
    metrics = [",".join(c for k, c in enumerate(r.split(",")) if k != 3) for r in rows]  # column 3: plan_ms
    z = np.load(out / "heightmaps.npz")
    s = json.loads((out / "summary.json").read_text())
    steps = [{k: v for k, v in json.loads(ln).items() if k != "wall_s"}  # wall_s: the sweep's wall time
             for ln in (out / "steps.jsonl").read_text().splitlines()]
    return {"metrics": metrics, "steps": steps,
            "maps": {k: z[k].tobytes() for k in z.files},
            "summary": {k: s[k] for k in ("final_emd_mm", "final_iou", "sweeps_done", "status", "lost_volume_m3")}}


def _cli(out: Path, *extra, kill_at=None):
    env = {k: v for k, v in os.environ.items() if k != "SANDSIM_KILL_AT"}
    if kill_at:
        env["SANDSIM_KILL_AT"] = kill_at
    return subprocess.run([sys.executable, "-m", "sandsim", *PUSH, *extra, f"hydra.run.dir={out}"], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=300)


def test_sigkilled_push_model_episode_resumes_bit_identical(tmp_path):
    """SIGKILL during a sweep, during sensing and between writing a checkpoint and renaming it;
    the same command then finishes the episode exactly as an uninterrupted run."""
    twin = tmp_path / "twin"
    assert _cli(twin).returncode == 0
    out = tmp_path / "run"
    for kill in ("sweep:3", "checkpoint:5", "sensing:8"):
        r = _cli(out, kill_at=kill)
        assert r.returncode == -9, (kill, r.stderr[-1500:])
        assert (out / "checkpoint.pkl").is_file() and not (out / "summary.json").exists()
    r = _cli(out)
    assert r.returncode == 0, r.stderr[-1500:]
    assert _record(out) == _record(twin)
    s = json.loads((out / "summary.json").read_text())
    assert [e["after_step"] for e in s["resumed"]] == [2, 4, 7]
    assert not (out / "checkpoint.pkl").exists() and not list(out.glob(".checkpoint.pkl.*"))


class _Interrupt(EpisodeCallback):
    """Stops the episode after sweep ``at`` as a kill would (an exception the episode does not catch)."""

    def __init__(self, at):
        self.at = at

    def on_step(self, episode, step, sweep, current, row, info):
        if step == self.at:
            raise KeyboardInterrupt


def _run(cfg, out, stop_at=None):
    ep = build(cfg)
    if stop_at is not None:
        ep.callbacks.append(_Interrupt(stop_at))
    config = OmegaConf.to_container(cfg, resolve=True)
    try:
        run_episode(ep, out, config=config)
    except KeyboardInterrupt:
        ep.world.close()


@pytest.mark.parametrize("overrides", [
    ["+task=letter", "planner=ours", "backend=sim", "volume_m3=1.5e-4", "sweeps=4",
     "backend.initial_settle_s=0.5", "backend.camera.noise_m=0.0005"],
    ["+task=gather", "planner=lookahead", "backend=push_model", "init=uniform", "sweeps=4"],
], ids=["sim", "lookahead"])
def test_resumed_episode_is_bit_identical(tmp_path, overrides):
    """The simulator's particles (and the camera's noise generator), LOOKAHEAD's observed sweeps and
    fitted model come back from the checkpoint: the rest of the episode runs as it would have."""
    cfg = _cfg(*overrides, "progress=false", "rerun.enabled=false")
    _run(cfg, tmp_path / "twin")
    out = tmp_path / "run"
    _run(cfg, out, stop_at=2)
    payload = pickle.loads((out / "checkpoint.pkl").read_bytes())
    assert payload["step"] == 1 and not (out / "summary.json").exists()  # sweep 2 is redone
    _run(cfg, out)
    assert _record(out) == _record(tmp_path / "twin")


def test_checkpoint_settings(tmp_path):
    cfg = _cfg(*PUSH, "checkpoint.keep=all")
    out = tmp_path / "all"
    _run(cfg, out, stop_at=3)
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [f"sweep_{k:04d}.pkl" for k in (1, 2)]
    off = tmp_path / "off"
    _run(_cfg(*PUSH, "checkpoint.enabled=false"), off, stop_at=3)
    assert not (off / "checkpoint.pkl").exists()
    # resume=false starts over: the stale checkpoint goes, the run finishes from sweep 1
    _run(_cfg(*PUSH, "resume=false"), out)
    assert "resumed" not in json.loads((out / "summary.json").read_text())


def test_a_checkpoint_of_another_configuration_is_refused(tmp_path):
    out = tmp_path / "run"
    _run(_cfg(*PUSH), out, stop_at=2)
    r = subprocess.run([sys.executable, "-m", "sandsim", *PUSH, "seed=1", f"hydra.run.dir={out}"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr[-1500:]
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("sandsim: error:")]
    assert len(lines) == 1 and "another configuration" in lines[0] and "Traceback" not in r.stderr


@pytest.mark.parametrize("override,message", [("checkpoint.keep=some", "checkpoint.keep='some'"),
                                              ("checkpoint.enabled=3", "checkpoint.enabled=3"),
                                              ("+checkpoint.every=2", "checkpoint.every")])
def test_bad_checkpoint_settings_exit_2(tmp_path, override, message):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "sandsim", *PUSH, override, f"hydra.run.dir={out}"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr[-1500:]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("sandsim: error:")]
    assert len(errors) == 1 and message in errors[0], r.stderr[-1500:]
    assert not out.exists() or not any(out.glob("*.csv"))
