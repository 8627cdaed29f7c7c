"""Fault injection on the hardware path (issue 28): every fault kind at a chosen sweep under both
policies (recover: the episode goes on; stop: failed.json, and the same command resumes from the
checkpoint), the frame checks, the schedule's draws, and bad fault settings refused."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from hardware.faults import CAMERA_FAULTS, KINDS, ROBOT_FAULTS, FaultSchedule, SensorFault
from hardware.sensors import DepthHeightMapSource
from planners.heightmap import Grid
from sandsim.experiment.episode import ConfigError, build, run
from sandsim.world import WorldError

ROOT = Path(__file__).resolve().parent.parent
BASE = ["+task=letter", "backend=hardware", "progress=false", "callbacks={}", "sweeps=2"]


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[*BASE, *overrides])


def _lines(path: Path) -> list[dict]:
    return [json.loads(ln) for ln in path.read_text().splitlines()]


def _fault(kind, policy, *extra):
    return _cfg(f"backend.on_fault={policy}", "backend.fake.faults.at_sweeps=[2]", f"backend.fake.faults.kinds=[{kind}]",
                *extra)


@pytest.mark.parametrize("kind", KINDS)
def test_recover_goes_on_and_records_the_fault(tmp_path, kind):
    summary = run(_fault(kind, "recover"), tmp_path)
    assert summary["status"] == "finished" and summary["sweeps_done"] == 2
    assert summary["faults"] == {"total": 1, "recovered": 1, "stopped": 0, "injected": 1, "by_kind": {kind: 1},
                                 "on_fault": "recover"}
    steps = _lines(tmp_path / "steps.jsonl")
    assert "faults" not in steps[0]
    (f,) = steps[1]["faults"]
    assert f["sweep"] == 2 and f["kind"] == kind and f["recovered"] and f["injected"]
    if kind in ROBOT_FAULTS:
        assert f["source"] == "robot" and steps[1]["completed"] is False
    else:  # re-taken: the observation fused its full number of good frames
        assert f["source"] == "camera" and f["frames_taken"] == 4 and f["good_frames"] == 3
    assert _lines(tmp_path / "faults.jsonl") == [f]
    assert not (tmp_path / "checkpoint.pkl").exists() and not (tmp_path / "failed.json").exists()


@pytest.mark.parametrize("kind", KINDS)
def test_stop_keeps_the_checkpoint_and_the_same_command_resumes(tmp_path, kind):
    cfg = _fault(kind, "stop")
    with pytest.raises(WorldError, match=kind):
        run(cfg, tmp_path)
    failed = json.loads((tmp_path / "failed.json").read_text())
    assert failed["status"] == "failed" and failed["sweeps_done"] == 1 and kind in failed["error"]
    assert failed["faults"]["stopped"] == 1 and failed["faults"]["by_kind"] == {kind: 1}
    assert (tmp_path / "checkpoint.pkl").is_file()
    summary = run(cfg, tmp_path)  # the same command: on from sweep 1; the fault happened, it does not repeat
    assert summary["status"] == "finished" and summary["sweeps_done"] == 2
    assert summary["faults"]["total"] == 1 and summary["faults"]["stopped"] == 1
    assert [r["after_step"] for r in summary["resumed"]] == [1]
    assert not (tmp_path / "failed.json").exists() and not (tmp_path / "checkpoint.pkl").exists()
    steps = _lines(tmp_path / "steps.jsonl")
    assert [s.get("step", s.get("event")) for s in steps] == [1, "resumed", 2]
    assert "faults" not in steps[2]


def test_stopped_twice_resumes_twice(tmp_path):
    cfg = _cfg("sweeps=3", "backend.on_fault=stop", "backend.fake.faults.at_sweeps=[2, 3]",
               "backend.fake.faults.kinds=[frame_dropped, reflex]")
    for kind in ("frame_dropped", "reflex"):
        with pytest.raises(WorldError, match=kind):
            run(cfg, tmp_path)
    summary = run(cfg, tmp_path)
    assert summary["status"] == "finished" and summary["faults"]["stopped"] == 2
    steps = _lines(tmp_path / "steps.jsonl")  # every sweep's line kept through both resumes
    assert [s.get("step", s.get("event")) for s in steps] == [1, "resumed", 2, "resumed", 3]


def test_a_stop_before_the_first_checkpoint_starts_over_without_the_fault(tmp_path):
    cfg = _cfg("backend.on_fault=stop", "backend.fake.faults.at_sweeps=[1]", "backend.fake.faults.kinds=[depth_nan]")
    with pytest.raises(WorldError, match="depth_nan"):
        run(cfg, tmp_path)
    assert not (tmp_path / "checkpoint.pkl").exists()  # nothing done yet: the same command starts over
    summary = run(cfg, tmp_path)
    assert summary["status"] == "finished" and summary["faults"]["stopped"] == 1 and "resumed" not in summary
    assert not (tmp_path / "failed.json").exists()


def test_too_many_bad_frames_under_recover(tmp_path):
    """Partial frames beyond the re-takes: their valid pixels are fused; dropped ones beyond them
    leave nothing to fuse and stop the episode (which then resumes)."""
    s = run(_fault("frame_partial", "recover", "backend.fake.faults.bad_frames=9", "backend.camera.retakes=1"),
            tmp_path / "partial")
    (f,) = _lines(tmp_path / "partial" / "faults.jsonl")
    assert s["status"] == "finished" and f["recovered"] and f["frames_taken"] == 4 and f["good_frames"] == 0
    assert f["partial_frames_fused"] == 3 and f["bad_frames"] == 4
    cfg = _fault("frame_dropped", "recover", "backend.fake.faults.bad_frames=9", "backend.camera.retakes=1")
    with pytest.raises(WorldError, match="no valid frame in 4"):
        run(cfg, tmp_path / "dropped")
    assert run(cfg, tmp_path / "dropped")["status"] == "finished"


def test_a_recovered_robot_plans_the_next_sweep_from_where_it_stopped(tmp_path):
    ep = build(_fault("reflex", "recover", "sweeps=3", "backend.fake.faults.at_fraction=0.4"))
    robot = ep.world.robot
    from sandsim.experiment.episode import run_episode

    run_episode(ep, tmp_path)
    assert len(robot.commands) == 3 and robot.fault is None
    stop = int(round(0.4 * robot.commands[1].t[-1] / 0.001))
    assert np.array_equal(robot.commands[2].q[0], robot.commands[1].q[stop])


def test_frame_checks():
    grid = Grid.for_workspace()
    src = DepthHeightMapSource(None, grid, np.eye(4), recover=True)
    full = np.ones((4, 4))
    assert src.check_frame(None) == "frame_dropped"
    assert src.check_frame(full * np.nan) == "depth_nan" and src.check_frame(full * 0) == "depth_empty"
    assert src.check_frame(full) is None
    half = full.copy()
    half[:2] = 0
    assert src.check_frame(half) == "frame_partial"
    some_nan = full.copy()
    some_nan[0, 0] = np.nan
    assert src.check_frame(some_nan) is None  # 15 of 16 valid: fused as before (NaN pixels are no return)
    src.reset()
    assert src.check_frame(half) is None  # nothing fuller seen since the reset
    stopping = DepthHeightMapSource(lambda: None, grid, np.eye(4))
    stopping.camera = type("Cam", (), {"depth_frame": staticmethod(lambda: (None, np.eye(3)))})()
    with pytest.raises(SensorFault, match="frame_dropped"):
        stopping.observe()


def test_schedule_draws():
    fixed = FaultSchedule(at_sweeps=[2, 4, 5], kinds=["reflex", "frame_partial"])
    assert [getattr(fixed.draw(s), "kind", None) for s in range(1, 7)] == [None, "reflex", None, "frame_partial",
                                                                         "reflex", None]
    assert fixed.draw(2) is None  # injected once
    a, b = FaultSchedule(random_rate=0.3, seed=7), FaultSchedule(random_rate=0.3, seed=7)
    draws = [(getattr(a.draw(s), "kind", None), getattr(b.draw(s), "kind", None)) for s in range(1, 200)]
    assert all(x == y for x, y in draws) and 30 < sum(x is not None for x, _ in draws) < 90
    assert {x for x, _ in draws} - {None} == set(KINDS)
    assert all(FaultSchedule(random_rate=1.0, kinds=list(CAMERA_FAULTS)).draw(s).source == "camera" for s in (1, 9))
    assert FaultSchedule.from_config({"at_sweeps": [], "random_rate": 0.0}) is None


@pytest.mark.parametrize("override, message", [
    ("backend.fake.faults.kinds=[meteor]", "backend.fake.faults.kinds"),
    ("backend.fake.faults.random_rate=1.5", "backend.fake.faults.random_rate=1.5"),
    ("backend.fake.faults.at_sweeps=[0]", "backend.fake.faults.at_sweeps"),
    ("backend.fake.faults.at_fraction=1.0", "backend.fake.faults.at_fraction"),
    ("backend.fake.faults.bad_frames=0", "backend.fake.faults.bad_frames"),
    ("+backend.fake.faults.rate=0.1", "backend.fake.faults.rate is not a setting"),
    ("backend.camera.retakes=-1", "backend.camera.retakes"),
    ("backend.camera.min_valid_fraction=0", "backend.camera.min_valid_fraction"),
])
def test_bad_fault_settings_are_refused(override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace(".", r"\.")):
        build(_cfg("backend.fake.faults.random_rate=0.1", override))


def test_robot_faults_need_the_fake_robot():
    with pytest.raises(ConfigError, match=r"need backend\.robot=fake"):
        build(_cfg("backend.robot=none", "backend.dry_run=true", "backend.fake.faults.at_sweeps=[1]"))


@pytest.mark.parametrize("override, message", [
    ("backend.on_fault=retry", "backend.on_fault='retry'; choose one of ['stop', 'recover']"),
    ("backend.fake.faults.kinds=[meteor]", "allowed: reflex, connection"),
])
def test_bad_fault_settings_exit_2(tmp_path, override, message):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "sandsim", *BASE, "backend.fake.faults.at_sweeps=[1]", override,
                        f"hydra.run.dir={out}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr[-1500:]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("sandsim: error:")]
    assert len(errors) == 1 and message in errors[0], r.stderr[-1500:]
    assert not out.exists() or not any(out.glob("*.csv"))
