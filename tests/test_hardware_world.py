"""backend=hardware with the fake robot and sensors: episodes, trajectory files, faults, bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from hardware.errors import RobotFault
from hardware.robots import HardwareUnavailable
from hardware.sensors import render_depth
from planners.heightmap import Grid, HeightMap, Sweep
from planners.push_model import push
from sandsim.world.backends.hardware import HardwareWorld
from sandsim.experiment.episode import ConfigError, build, run, run_episode
from sandsim.tasks.inits import InitialDistribution
from tabletop.sensing import pinhole_intrinsics
from sandsim.world import WorldError

CONF = str(Path(__file__).resolve().parent.parent / "conf")


def _cfg(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="config", overrides=["backend=hardware", "progress=false", "callbacks={}",
                                                        *overrides])


def _init():
    return InitialDistribution(name="blob1", seed=0, workspace_m=(0, 0.5, 0, 0.5))


def test_fake_episode_writes_trajectories_matching_the_robot_commands(tmp_path):
    cfg = _cfg("+task=letter", "sweeps=3")
    ep = build(cfg)
    robot = ep.world.robot
    summary = run_episode(ep, tmp_path)
    assert summary["status"] == "finished" and summary["sweeps_done"] == 3
    files = sorted((tmp_path / "trajectories").glob("sweep_*.npz"))
    assert [f.name for f in files] == ["sweep_001.npz", "sweep_002.npz", "sweep_003.npz"]
    assert len(robot.commands) == 3
    for f, cmd in zip(files, robot.commands):
        z = np.load(f)
        assert str(z["robot_model"]) == "fr3"
        for k in ("t", "q", "dq", "ddq"):
            assert np.array_equal(z[k], getattr(cmd, k))
        assert np.allclose(np.diff(z["t"]), 0.001)
    # consecutive motions start where the previous one ended (measured q)
    assert np.array_equal(robot.commands[1].q[0], robot.commands[0].q[-1])
    steps = [json.loads(line) for line in open(tmp_path / "steps.jsonl")]
    assert steps[0]["trajectory"] == "trajectories/sweep_001.npz" and steps[0]["dry_run"] is False


def test_fake_world_is_swept_along_forward_kinematics_of_the_commands():
    grid = Grid.for_workspace()
    w = HardwareWorld(grid, 1e-3, robot="fake", sensor="fake")
    w.reset(_init())
    before = w.scene.observe()
    sweep = Sweep([0.1, 0.2], [0.4, 0.3])
    w.execute(sweep)
    cmd = w.robot.commands[-1]
    p = w.setup.tool_position(cmd.q)
    contact = np.flatnonzero(p[:, 2] <= w.planner.geometry.sweep_height_m + w.contact_tol_m)
    executed = Sweep(p[contact[0], :2], p[contact[-1], :2], w.spatula_width_m)
    assert np.allclose(executed.start_m, sweep.start_m, atol=1e-3) and np.allclose(executed.end_m, sweep.end_m, atol=1e-3)
    assert np.allclose(w.scene.observe().heights_m, push(before, executed).heights_m)
    assert not np.allclose(w.scene.observe().heights_m, before.heights_m)  # material moved


def test_fake_camera_height_map_matches_the_world():
    grid = Grid.for_workspace()
    w = HardwareWorld(grid, 1e-3, robot="fake", sensor="fake")
    w.reset(_init())
    truth = w.scene.observe()
    seen = w.observe()
    assert abs(seen.volume_m3 - truth.volume_m3) < 0.1 * truth.volume_m3
    assert np.median(np.abs(seen.heights_m - truth.heights_m)) < 1e-3


def test_render_depth_of_a_flat_layer():
    grid = Grid.for_workspace()
    hm = HeightMap(np.full(grid.shape, 0.01), grid)
    from hardware.kinematics import pose_matrix

    T = pose_matrix((0.25, 0.25, 0.9), (np.pi, 0, 0))
    d = render_depth(hm, pinhole_intrinsics(320, 240, np.radians(60)), T, (240, 320))
    assert np.allclose(d[d > 0], 0.89)  # camera 0.9 m above the table, layer 1 cm thick


def test_dry_run_plans_and_writes_but_never_moves(tmp_path):
    cfg = _cfg("+task=letter", "sweeps=2", "backend.dry_run=true")
    ep = build(cfg)
    q0 = ep.world.robot.measured_q()
    summary = run_episode(ep, tmp_path)
    assert summary["status"] == "finished"
    assert len(list((tmp_path / "trajectories").glob("*.npz"))) == 2
    assert ep.world.robot.commands == [] and np.array_equal(ep.world.robot.measured_q(), q0)
    z = np.load(tmp_path / "trajectories" / "sweep_001.npz")
    assert bool(z["dry_run"])


def test_dry_run_without_a_robot(tmp_path):
    summary = run(_cfg("+task=letter", "sweeps=1", "backend.dry_run=true", "backend.robot=none"), tmp_path)
    assert summary["status"] == "finished" and (tmp_path / "trajectories" / "sweep_001.npz").exists()


def test_reflex_mid_sweep_stops_the_episode_and_locks_the_robot(tmp_path):
    cfg = _cfg("+task=letter", "sweeps=3", "backend.fake.fault_at_s=2.0")
    ep = build(cfg)
    with pytest.raises(WorldError, match="reflex"):
        run_episode(ep, tmp_path)
    failed = json.loads((tmp_path / "failed.json").read_text())
    assert failed["status"] == "failed" and failed["sweeps_done"] == 0
    assert (tmp_path / "metrics.csv").read_text().count("\n") == 2  # header + initial state kept
    robot = ep.world.robot
    assert len(robot.commands[0].q) > 2001 and np.array_equal(robot.measured_q(), robot.commands[0].q[2000])
    # locked: nothing moves until an explicit recovery, and nothing was retried
    with pytest.raises(RobotFault, match="recover"):
        robot.execute(robot.commands[0])
    assert len(robot.commands) == 1
    robot.recover()
    w = ep.world
    w.execute(Sweep([0.1, 0.2], [0.3, 0.2]))  # plans from where the reflex left the arm
    assert len(robot.commands) == 2


@pytest.mark.parametrize("overrides, match", [
    (["backend.robot=none"], "no robot to move"),
    (["backend.robot=kuka"], "backend.robot='kuka'"),
    (["backend.robot_model=ur5"], "robot_model='ur5'"),
    (["backend.robot=franky"], "needs backend.hostname"),
    (["backend.sensor=replay"], "needs backend.replay_path"),
    (["backend.sensor=lidar"], "backend.sensor='lidar'"),
    (["backend.sensor=sim"], "needs backend.fake.world=sim"),
    (["backend.fake.world=mpm"], "backend.fake.world='mpm'"),
    (["backend=sim_franka", "backend.spatula_width_m=0.1"], "0.07 m wide"),
])
def test_bad_config_is_refused_before_motion(overrides, match):
    with pytest.raises(ConfigError, match=match):
        build(_cfg("+task=letter", *overrides))


def test_missing_camera_is_refused():
    with pytest.raises((HardwareUnavailable, ConfigError), match="realsense"):
        build(_cfg("+task=letter", "backend.sensor=realsense"))


def test_missing_robot_is_refused():
    pytest.importorskip("franky")
    with pytest.raises(ConfigError, match="cannot connect"):
        build(_cfg("+task=letter", "backend.robot=franky", "backend.hostname=127.0.0.251", "backend.realtime=false"))


def test_replay_source_reads_height_maps_and_point_clouds(tmp_path):
    grid = Grid.for_workspace()
    h = np.zeros(grid.shape)
    h[5:10, 5:10] = 0.02
    np.savez(tmp_path / "a_map.npz", heights_m=h)
    xy = grid.centres_m()
    z = h.ravel()
    np.save(tmp_path / "b_cloud.npy", np.column_stack([xy, z]))
    w = HardwareWorld(grid, 1e-3, robot="fake", sensor="replay", replay_path=str(tmp_path))
    w.reset(_init())
    assert np.allclose(w.observe().heights_m, h)
    assert np.allclose(w.observe().heights_m, h, atol=1e-9)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        HardwareWorld(grid, 1e-3, sensor="replay", replay_path=str(tmp_path / "nope"))
