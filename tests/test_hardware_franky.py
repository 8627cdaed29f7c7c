"""Integration: the franky adapter drives franky-sim (a simulated FR3 speaking the libfranka protocol)
on a loopback address this test starts, through a short episode of real sweeps on the push-model
height map."""

import random
import select
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from tests.test_hardware_world import CONF

franky_sim = pytest.importorskip("franky_sim")
pytest.importorskip("franky")
pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parent.parent
READY_TIMEOUT_S = 120.0  # MuJoCo model load and server start, generous for a loaded machine


@pytest.fixture(scope="module")
def sim_host():
    """Start tests/franky_sim_server.py in its own process on a free loopback address chosen at
    random (no clash with another test run or a stale server), wait until it listens, and stop it."""
    rng = random.Random()
    candidates = [f"127.{rng.randrange(1, 255)}.{rng.randrange(256)}.{rng.randrange(1, 255)}" for _ in range(40)]
    proc = subprocess.Popen([sys.executable, "-m", "tests.franky_sim_server", *candidates], cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], READY_TIMEOUT_S)
        line = proc.stdout.readline() if ready else ""
        if not line.startswith("READY "):
            pytest.fail(f"franky-sim server did not start within {READY_TIMEOUT_S} s "
                        f"(exit code {proc.poll()}, said {line!r})")
        yield line.split()[1]
    finally:
        proc.stdin.close()  # the server stops its loop and cleans up
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.terminate()
            proc.wait(timeout=10)


def test_franky_episode_against_franky_sim(sim_host, tmp_path):
    from sandsim.experiment.episode import build, run_episode

    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            "+task=letter", "sweeps=2", "progress=false", "callbacks={}", "backend=hardware",
            "backend.robot=franky", f"backend.hostname={sim_host}", "backend.realtime=false",
            "backend.robot_model=fr3", "backend.sensor=fake",
            "backend.motion.sweep_speed_mps=0.2", "backend.motion.move_speed_mps=0.4"])
    ep = build(cfg)
    world = ep.world
    sent = []
    execute = world.robot._execute

    def spy(traj):
        res = execute(traj)
        sent.append((traj, res))
        return res

    world.robot._execute = spy
    summary = run_episode(ep, tmp_path)
    assert summary["status"] == "finished" and summary["sweeps_done"] == 2
    assert len(sent) == 2
    for k, (traj, res) in enumerate(sent):
        z = np.load(tmp_path / "trajectories" / f"sweep_{k + 1:03d}.npz")
        assert np.array_equal(z["q"], traj.q)
        # commanded targets (tight): franky's generator passes through every waypoint we sent, so
        # the nearest recorded command differs from it at most by the trajectory's motion over the
        # control cycle there (1 ms when no robot state was skipped; a loaded client can skip
        # states and then sees a longer cycle, so the cycle is read from the recorded times)
        period = world.robot.period_steps
        idx = np.array(list(range(period, len(traj.q), period)) + [len(traj.q) - 1])
        t_rec = res.t_s
        cycle_s = np.diff(t_rec)
        assert np.all(cycle_s > 0) and np.median(cycle_s) == pytest.approx(0.001, abs=1e-6)
        d = np.linalg.norm(res.q_commanded[:, None, :] - traj.q[idx][None, :, :], axis=2)
        nearest = d.argmin(axis=0)
        around = np.maximum(cycle_s[np.clip(nearest - 1, 0, len(cycle_s) - 1)],
                            cycle_s[np.clip(nearest, 0, len(cycle_s) - 1)])
        bound = np.linalg.norm(traj.dq[idx], axis=1) * np.maximum(around, 0.001) + 1e-6
        assert np.all(d.min(axis=0) <= bound), (d.min(axis=0) - bound).max()
        assert np.median(d.min(axis=0)) < 1e-9
        # the waypoints are met in the order they were sent
        assert np.all(np.diff(nearest) >= 0)
        # ... ends exactly at the trajectory's end; it starts from the simulated arm's own state, which
        # sags a little under gravity between motions (loose)
        assert np.abs(res.q_commanded[0] - traj.q[0]).max() < 0.03
        assert np.abs(res.q_commanded[-1] - traj.q[-1]).max() < 1e-6
        # measured joint positions (loose): the simulated joint controller tracks within a few 0.01 rad
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(traj.q).query(res.q_measured)
        assert dist.max() < 0.08
    # the fake world followed FK of the measured motion: material moved
    hm = np.load(tmp_path / "heightmaps.npz")
    assert not np.allclose(hm["initial"], hm["final"])
