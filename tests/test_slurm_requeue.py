"""SLURM's warning signal (time limit near, or preemption): the job stops after the sweep in flight with
its checkpoint, is requeued through submitit, and the requeued job ends as the uninterrupted episode.

The test marked ``slurm`` runs a real multirun on the single-node cluster of ``.ci/slurm-up`` with a
time limit (1 min, SLURM's least) shorter than the episode; the others drive the job's side
(:class:`hydra_plugins.sandsim_launcher.slurm_launcher.StopAtBoundary`) with real signals in this
process and stand-ins for submitit's handler and ``scontrol requeue``.
"""

import json
import os
import pickle
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from omegaconf import OmegaConf
from submitit.core.utils import DelayedSubmission

from hydra_plugins.sandsim_launcher.slurm_launcher import StopAtBoundary
from sandsim.experiment import checkpoint as ckpt
from sandsim.experiment.episode import EpisodeCallback, build, run_episode
from tests.test_checkpoint import _cfg, _record
from tests.test_slurm import _args, _array_jobs, _run, _sacct, _unavailable, cluster, turn  # noqa: F401 - fixtures

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
GATHER = ["+task=gather", "backend=push_model", "progress=false", "rerun.enabled=false"]


# --- the job's side, in this process ---------------------------------------------------------------

class _Job:
    """Stands in for the launcher: the callable submitit pickles, whose ``checkpoint()`` resubmits it."""

    def __call__(self, *args):
        return args

    def checkpoint(self, *args):
        return DelayedSubmission(self, *args)


class _Env:
    """Stands in for submitit's SlurmJobEnvironment: ``_requeue`` records what the run folder held."""

    def __init__(self, out: Path):
        self.out, self.requeued = out, []

    def _requeue(self, countdown):
        saved = pickle.loads((self.out / ckpt.FILE).read_bytes()) if (self.out / ckpt.FILE).exists() else None
        self.requeued.append({"countdown": countdown, "checkpoint_step": saved and saved["step"],
                              "thread": threading.current_thread().name})


def _stop(tmp_path, out, *, timed_out=True, countdown=2, signal_delay_s=120.0):
    delayed = DelayedSubmission(_Job(), "overrides")
    delayed.set_timeout(60, countdown)
    handler = SimpleNamespace(has_timed_out=lambda: timed_out, _delayed=delayed, _start_time=time.time(),
                              _job_paths=SimpleNamespace(submitted_pickle=tmp_path / "submitted.pkl"))
    exits = []
    stop = StopAtBoundary(_Env(out), handler, signal_delay_s, lambda: out, exit=exits.append)
    return stop, exits


class _SignalAt(EpisodeCallback):
    """Sends this process SIGUSR2 while sweep ``at`` is in flight (executed, its checkpoint not yet
    written), then sleeps ``sleep_s`` (a sweep that goes on)."""

    def __init__(self, at, sleep_s=0.0):
        self.at, self.sleep_s = at, sleep_s

    def on_step(self, episode, step, sweep, current, row, info):
        if step == self.at:
            os.kill(os.getpid(), signal.SIGUSR2)
            time.sleep(self.sleep_s)


def _episode(cfg, out, stop, *callbacks):
    """Run the episode as the job does (:meth:`StopAtBoundary.armed` on SIGUSR2)."""
    ep = build(cfg)
    ep.callbacks.extend(callbacks)
    previous = signal.getsignal(signal.SIGUSR2)
    try:
        with stop.armed(signal.SIGUSR2):
            return run_episode(ep, out, config=OmegaConf.to_container(cfg, resolve=True))
    finally:
        signal.signal(signal.SIGUSR2, previous)


def test_signal_mid_sweep_stops_after_its_checkpoint_and_the_requeued_job_ends_identical(tmp_path):
    cfg = _cfg(*GATHER, "sweeps=6")
    twin = tmp_path / "twin"
    run_episode(build(cfg), twin, config=OmegaConf.to_container(cfg, resolve=True))
    out = tmp_path / "run"
    stop, exits = _stop(tmp_path, out)
    with pytest.raises(SystemExit) as ended:
        _episode(cfg, out, stop, _SignalAt(3))
    assert ended.value.code == -1 and stop.state == "requeued" and not exits
    # the sweep in flight was finished and checkpointed, then the job stopped: no summary
    assert pickle.loads((out / ckpt.FILE).read_bytes())["step"] == 3
    assert len((out / "metrics.csv").read_text().splitlines()) == 1 + 4  # header, rows 0..3
    assert not (out / "summary.json").exists() and not (out / "failed.json").exists()
    assert stop.env.requeued == [{"countdown": 1, "checkpoint_step": 3, "thread": "MainThread"}]
    assert stop.requeue() is False  # once
    resubmitted = DelayedSubmission.load(tmp_path / "submitted.pkl")  # what the requeued job runs
    assert resubmitted.args == ("overrides",) and resubmitted._timeout_countdown == 1
    assert resubmitted._timeout_min == 60

    again, _ = _stop(tmp_path, out, countdown=1)
    summary = _episode(cfg, out, again)  # the requeued job: the same command, the same run folder
    assert [e["after_step"] for e in summary["resumed"]] == [3]
    assert _record(out) == _record(twin)
    assert not again.env.requeued and again.state == "finished"


def test_no_sweep_boundary_in_time_requeues_from_the_last_checkpoint(tmp_path):
    """The signal comes with less notice than the sweep in flight needs: the watchdog requeues the
    job from the previous sweep's checkpoint while that sweep is still running."""
    cfg = _cfg(*GATHER, "sweeps=3")
    out = tmp_path / "run"
    stop, exits = _stop(tmp_path, out, signal_delay_s=5.0)  # notice 5 s - MARGIN_S: at once
    _episode(cfg, out, stop, _SignalAt(2, sleep_s=1.0))
    (requeued,) = stop.env.requeued
    assert requeued["checkpoint_step"] == 1 and requeued["thread"] != "MainThread"
    assert exits == [255]  # the job's process ends there (here: recorded, and the episode went on)
    assert stop.state == "requeued"


def test_timed_out_job_without_a_checkpoint_is_not_requeued_a_preempted_one_is(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    stop, exits = _stop(tmp_path, out, signal_delay_s=5.0)
    stop.on_signal(signal.SIGUSR2)
    stop.watchdog.join(5)
    assert stop.state == "ignored" and not stop.env.requeued and not exits
    pre, exits = _stop(tmp_path, out, timed_out=False, signal_delay_s=5.0)  # starting over is all it can do
    pre.on_signal(signal.SIGUSR2)
    pre.watchdog.join(5)
    assert pre.state == "requeued" and pre.env.requeued[0]["countdown"] == 2 and exits == [255]


def test_requeues_used_up_the_job_runs_on_and_preemption_does_not_count(tmp_path, capfd):
    cfg = _cfg(*GATHER, "sweeps=4")
    out = tmp_path / "run"
    stop, _ = _stop(tmp_path, out, countdown=0)
    summary = _episode(cfg, out, stop, _SignalAt(2))
    assert summary["sweeps_done"] == 4 and stop.state == "ignored" and not stop.env.requeued
    assert "requeued max_num_timeout times already; it runs on" in capfd.readouterr().err
    pre, _ = _stop(tmp_path, tmp_path / "pre", timed_out=False, countdown=0)
    with pytest.raises(SystemExit):
        _episode(cfg, tmp_path / "pre", pre, _SignalAt(2))
    assert pre.env.requeued == [{"countdown": 0, "checkpoint_step": 2, "thread": "MainThread"}]


def test_a_signal_after_the_episode_is_ignored(tmp_path):
    """Neither a requeue of a finished job nor a kill while it writes its result and exits."""
    stop, _ = _stop(tmp_path, tmp_path)
    previous = signal.getsignal(signal.SIGUSR2)
    try:
        with stop.armed(signal.SIGUSR2):
            assert signal.getsignal(signal.SIGUSR2) == stop.on_signal
        assert signal.getsignal(signal.SIGUSR2) == signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGUSR2)
        assert stop.state == "finished" and not stop.env.requeued and stop.watchdog is None
    finally:
        signal.signal(signal.SIGUSR2, previous)


# --- a real multirun on the cluster --------------------------------------------------------------------

@pytest.mark.slurm
def test_job_past_its_time_limit_is_requeued_and_ends_as_the_uninterrupted_run(turn, tmp_path):
    """90 sweeps of 0.5 s (45 s) against a 1-minute limit, the signal 20 s before it: SLURM sends it
    at its first 30-s check at least 10 s after the job starts (10-40 s in; a requeued job restarts
    about 15 s after it stopped, so about 15 s in), so the job is requeued at least once; it finishes,
    and ends bit-identical to the same episode run here without a break (run meanwhile). (A signal
    less than a few seconds into the job would kill it before Python handles it.)"""
    conf = subprocess.run(["scontrol", "show", "config"], capture_output=True, text=True, env=turn["env"],
                          timeout=30).stdout
    hold = re.search(r"cred_expire=(\d+)", conf)
    if hold is None or int(hold.group(1)) > 30:
        _unavailable("this cluster holds a requeued job 120 s (AuthInfo without .ci/slurm-up's cred_expire=10): "
                     "restart it with bash .ci/slurm-down && bash .ci/slurm-up")
    episode = [*GATHER[:1], "sweeps=90"]
    twin = tmp_path / "twin"
    local = subprocess.Popen([PY, "-m", "sandsim", *episode, *GATHER[1:], f"hydra.run.dir={twin}"], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sweep = tmp_path / "grid"
    t0 = time.monotonic()
    try:
        r = _run(turn, _args(turn, sweep, *episode, "hydra.launcher.timeout_min=1",
                             "hydra.launcher.signal_delay_s=20", "hydra.launcher.max_num_timeout=8", pace_s=0.5),
                 timeout=600)
        wall = time.monotonic() - t0
        _, err = local.communicate(timeout=300)
    finally:
        if local.poll() is None:
            local.kill()
    assert local.returncode == 0, err[-2000:]
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 finished, 0 failed, 0 unfinished" in r.stdout and "ended without a result" not in r.stderr
    (job,) = _array_jobs(sweep).values()
    assert _sacct(turn, [job])[job]["state"] == "COMPLETED"
    attempts = subprocess.run(["sacct", "-D", "-X", "-n", "-P", "-o", "State", "-j", job], capture_output=True,
                              text=True, env=turn["env"], timeout=30, check=True).stdout.split()
    requeues = attempts.count("REQUEUED")
    assert requeues >= 1 and attempts[-1] == "COMPLETED", attempts
    run = next(sweep.glob("0_*"))
    summary = json.loads((run / "summary.json").read_text())
    resumed = [e["after_step"] for e in summary["resumed"]]
    assert len(resumed) == requeues and resumed == sorted(resumed) and all(e["exact"] for e in summary["resumed"])
    log = (sweep / ".submitit" / job / f"{job}_0_log.err").read_text()
    assert log.count("SIGUSR2: its time limit is near") == requeues
    assert [int(s) for s in _stopped_after(log)] == resumed  # each stopped at a sweep boundary, resumed there
    assert _record(run) == _record(twin)  # final EMD, metrics.csv, steps.jsonl, heightmaps.npz
    assert not (run / ckpt.FILE).exists() and not (run / "failed.json").exists()
    print(f"requeued {requeues} times (after sweeps {resumed}); multirun wall {wall:.0f} s")


def _stopped_after(log: str) -> list[str]:
    """The sweeps after which the job's log says it stopped."""
    return [ln.split("stopped after sweep ")[1].split(",")[0] for ln in log.splitlines()
            if "stopped after sweep " in ln]
