"""Integration: the franky adapter drives franky-sim (a simulated FR3 speaking the libfranka protocol)
on a loopback address this test starts, through a short episode of real sweeps on the push-model
height map."""

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from tests.test_hardware_world import CONF

franky_sim = pytest.importorskip("franky_sim")
pytest.importorskip("franky")
pytest.importorskip("mujoco")

HOST = "127.0.0.77"


@pytest.fixture(scope="module")
def sim_server():
    from franky_sim.mujoco_simulator import MujocoSimulator

    sim = MujocoSimulator()
    sim.init()
    sim.add_robot()
    server = franky_sim.SimulationServer(sim, hostname_candidates=[HOST])
    server.init()
    server.run_async()
    yield server
    server.cleanup()
    sim.cleanup()


def test_franky_episode_against_franky_sim(sim_server, tmp_path):
    from sandsim.episode import build, run_episode

    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            "+task=letter", "sweeps=2", "progress=false", "callbacks={}", "backend=hardware",
            "backend.robot=franky", f"backend.hostname={HOST}", "backend.realtime=false",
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
        # commanded targets (tight): franky's generator passes through every waypoint we sent ...
        period = world.robot.period_steps
        idx = list(range(period, len(traj.q), period)) + [len(traj.q) - 1]
        d = np.linalg.norm(res.q_commanded[:, None, :] - traj.q[idx][None, :, :], axis=2).min(axis=0)
        # (to within one control cycle of motion, where a waypoint falls between two 1 ms samples)
        bound = np.linalg.norm(traj.dq[idx], axis=1) * 0.001 + 1e-6
        assert np.all(d <= bound), (d - bound).max()
        assert np.median(d) < 1e-9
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
