"""Simulator parity (backend=sim_franka): the Taichi simulator's spatula follows the forward kinematics
of the validated joint trajectory that is written to trajectories/ — the one a robot would get."""

import json

import numpy as np
import pytest

from hardware.timing import DT_S
from sandsim.experiment.episode import build, run_episode
from tests.test_hardware_world import _cfg

pytest.importorskip("taichi")


def test_sim_spatula_follows_forward_kinematics_of_the_trajectory(tmp_path):
    cfg = _cfg("+task=gather", "backend=sim_franka", "sweeps=2", "volume_m3=2e-5", "init=blob1",
               "backend.sim.initial_settle_s=0.3", "backend.sim.spatula.settle_s=0.05")
    ep = build(cfg)
    world = ep.world
    assert world.name == "sim_franka"
    replayed = []
    execute_tool_path = world.scene.execute_tool_path

    def spy(t_s, position_m, yaw_rad):
        replayed.append((np.array(t_s), np.array(position_m), np.array(yaw_rad)))
        return execute_tool_path(t_s, position_m, yaw_rad)

    world.scene.execute_tool_path = spy
    summary = run_episode(ep, tmp_path)
    assert summary["status"] == "finished" and summary["sweeps_done"] == 2 and summary["backend"] == "sim_franka"
    assert len(replayed) == 2 and len(world.robot.commands) == 2
    for n, (cmd, path) in enumerate(zip(world.robot.commands, replayed)):
        _check_replay(world, np.load(tmp_path / "trajectories" / f"sweep_{n + 1:03d}.npz"), cmd, *path)
    # the simulated material felt it: grains moved, none lost
    hm = np.load(tmp_path / "heightmaps.npz")
    assert not np.allclose(hm["initial"], hm["final"])
    step_info = json.loads((tmp_path / "steps.jsonl").read_text().splitlines()[0])
    assert step_info["trajectory"] == "trajectories/sweep_001.npz"
    assert step_info["n_particles"] == world.scene.n_particles and step_info["lost_volume_m3"] == 0.0
    assert step_info["sim_s"] == pytest.approx(world.robot.commands[0].t[-1], abs=0.01)


def _check_replay(world, z, cmd, t, pos, yaw):
    for k in ("t", "q", "dq", "ddq"):
        assert np.array_equal(z[k], getattr(cmd, k))
    # the replayed path is the forward kinematics of the trajectory, every path_period_s, ends included
    step = int(round(world.path_period_s / DT_S))
    idx = np.unique(np.append(np.arange(0, len(z["t"]), step), len(z["t"]) - 1))
    assert np.array_equal(t, z["t"][idx])
    T = world.setup.tool_pose(z["q"][idx])
    assert np.allclose(pos, T[:, :3, 3], atol=1e-12)
    # on the sweep segment the blade is vertical and runs along the planned line at the sweep height
    names, bounds = list(z["segment_names"]), z["segment_bounds"]
    a, b = bounds[names.index("sweep")]
    on = (idx >= a) & (idx <= b)
    assert on.sum() > 10 and np.all(-T[on, 2, 2] > np.cos(np.radians(1.0)))
    s0, s1 = z["sweep_start_m"], z["sweep_end_m"]
    d = (s1 - s0) / np.linalg.norm(s1 - s0)
    lateral = (pos[on, :2] - s0) @ np.array([-d[1], d[0]])
    assert np.abs(lateral).max() < 1e-3
    assert np.abs(pos[on, 2] - world.planner.geometry.sweep_height_m).max() < 1e-3
    # the yaw handed to the simulator is the blade normal: the sweep direction up to sign
    assert np.allclose(np.abs(np.cos(yaw[on]) * d[0] + np.sin(yaw[on]) * d[1]), 1.0, atol=1e-3)
