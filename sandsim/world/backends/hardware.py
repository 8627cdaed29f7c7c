"""``backend=hardware``: sweeps on a Franka arm, observed by a depth camera.

Per sweep (:meth:`HardwareWorld.execute`): read the measured configuration, plan the five-segment
motion (:class:`hardware.planning.SweepMotionPlanner`), validate it against the robot model's
limits, write ``trajectories/sweep_NNN.npz`` in the run folder, and only then (unless
``dry_run``) send it. Everything vendor-specific is in :mod:`hardware` and imported when the chosen
robot or camera is built.

Choices (``conf/backend/hardware.yaml``):

* ``robot``: ``fake`` (records commands; sweeps a push-model world along the forward kinematics
  of what it executed), ``franky`` (franky-control), ``panda_py`` (panda-python), or ``none``
  (only with ``dry_run``);
* ``sensor``: ``fake`` (a virtual depth camera rendering the fake world), ``realsense``, ``replay``,
  or ``sim`` (the simulator's own virtual camera, with ``fake.world=sim``);
* ``fake.world``: what fake robots sweep — ``push_model`` or ``sim`` (the Taichi simulator, whose
  spatula replays the forward kinematics of the very trajectory that was validated and written to
  ``trajectories/``; ``backend=sim_franka`` is this with the simulator's settings of ``backend=sim``);
* ``robot_model``: ``fer`` (Panda) or ``fr3`` (``conf/robot_model/``);
* ``on_fault``: what a robot fault mid-motion or a bad depth frame does (:mod:`hardware.faults`):
  ``stop`` the episode (``failed.json`` names the fault; the last sweep's checkpoint stays and the
  same command resumes it) or ``recover`` (:meth:`~hardware.robots.RobotBase.recover`, the next
  sweep planned from where the arm stopped; a bad frame re-taken up to ``camera.retakes`` times,
  then what is valid fused). Every fault is a line of the run folder's ``faults.jsonl`` and of its
  sweep's ``steps.jsonl`` entry (``faults``), and ``summary.json`` counts them;
* ``fake.faults``: the fake robot's and fake camera's fault injector
  (:class:`hardware.faults.FaultSchedule`: chosen sweeps, or random ones at a seeded rate).

Cell layout (defaults, documented in the README): the table frame is the workspace frame, the
robot base sits at ``(0.25, -0.16, -0.25)`` m — centred 0.16 m behind the workspace's near edge,
its mounting plate 0.25 m below the table top — facing the workspace (yaw +90 deg). With a 0.20 m
spatula (0.307 m from the wrist's last axis to the blade edge) this is where one IK branch reaches
the whole 0.5 m x 0.5 m workspace with the blade vertical, from the sweep height up to the
clearance height, for both the Panda and the FR3. The reasons: the far corners (0.79 m from a base
0.25 m behind) are out of reach above a few centimetres, so the base moves closer; a point close
in front of the base is then reachable with the usual posture (elbow up, joint 1 facing the tool)
only if the wrist can drop well below the shoulder (elbow limit), so the base moves down. Every
pose of a 15 x 15 grid x {0, 5, 60, 130} mm x 9 blade yaws has an IK solution 0.1 rad inside every
joint limit (``python -m hardware.reachability``, an independent analytic IK; the old layout
0.25 m behind and 0.15 m below fails at the far corners from 6 cm up); tests/test_hardware_trajectory.py
plans sweeps between all corners and edge midpoints, and random sweeps, for both models.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from hardware.errors import RobotFault
from hardware.timing import DT_S
from planners.heightmap import DEFAULT_SPATULA_WIDTH_M, Grid, HeightMap, Sweep
from sandsim.tasks.inits import InitialDistribution
from tabletop.io import atomic_save_npz
from sandsim.world import World, WorldError

FAULTS_FILE = "faults.jsonl"

__all__ = ["HardwareWorld", "ROBOTS", "SENSORS"]

log = logging.getLogger("sandsim.hardware")

ROBOTS = ("fake", "franky", "panda_py", "none")
SENSORS = ("fake", "realsense", "replay", "sim")
FAKE_WORLDS = ("push_model", "sim")


def _plain(node) -> dict:
    """A config node (DictConfig or mapping, or None) as a plain dict, interpolations resolved."""
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node or {})


class HardwareWorld(World):
    """A real (or fake) robot cell as a :class:`~sandsim.world.World`. See the module docstring."""

    name = "hardware"

    def __init__(self, grid: Grid, volume_m3: float, robot: str = "fake", robot_model: str = "fr3",
                 sensor: str = "fake", dry_run: bool = False, hostname: str | None = None, realtime: bool = True,
                 replay_path: str | None = None, replay_frame: str = "table",
                 base_xyz_m=(0.25, -0.16, -0.25), base_rpy_rad=(0.0, 0.0, np.pi / 2),
                 tool_xyz_m=(0.0, 0.0, 0.2), tool_rpy_rad=(0.0, 0.0, 0.0),
                 spatula_width_m: float = DEFAULT_SPATULA_WIDTH_M, geometry: dict | None = None,
                 motion: dict | None = None, camera: dict | None = None, fusion: dict | None = None,
                 fake: dict | None = None, franky: dict | None = None, sim: dict | None = None,
                 on_fault: str = "stop", **_ignored):
        super().__init__(grid, volume_m3)
        from hardware.ik import solve_ik
        from hardware.kinematics import ArmSetup, load_robot_model, pose_matrix
        from hardware.path import SweepGeometry
        from hardware.planning import SweepMotionPlanner

        if robot not in ROBOTS:
            raise ValueError(f"backend.robot={robot!r}; choose one of {list(ROBOTS)}")
        if sensor not in SENSORS:
            raise ValueError(f"backend.sensor={sensor!r}; choose one of {list(SENSORS)}")
        if robot == "none" and not dry_run:
            raise ValueError("backend.robot=none: no robot to move; set backend.robot=fake|franky|panda_py "
                             "or backend.dry_run=true")
        from hardware.faults import POLICIES

        if on_fault not in POLICIES:
            raise ValueError(f"backend.on_fault={on_fault!r}; choose one of {list(POLICIES)}")
        self.on_fault = on_fault
        self.dry_run = bool(dry_run)
        self.spatula_width_m = float(spatula_width_m)
        if not self.spatula_width_m > 0:
            raise ValueError(f"backend.spatula_width_m={spatula_width_m!r} must be a positive width in metres")
        self.model = load_robot_model(robot_model)
        self.setup = ArmSetup(self.model, pose_matrix(base_xyz_m, base_rpy_rad), pose_matrix(tool_xyz_m, tool_rpy_rad))
        geometry = dict(geometry or {})
        if geometry.get("reference_yaw_rad") is None:
            T_home = self.setup.tool_pose(self.model.q_home_rad)
            geometry["reference_yaw_rad"] = float(np.arctan2(T_home[1, 0], T_home[0, 0]))
        if "park_xy_m" in geometry:
            geometry["park_xy_m"] = tuple(float(v) for v in geometry["park_xy_m"])
        try:
            geom = SweepGeometry(**geometry)
        except TypeError as exc:
            raise ValueError(f"backend.geometry: {exc}") from None
        try:
            self.planner = SweepMotionPlanner(self.setup, grid, geom, **dict(motion or {}))
        except TypeError as exc:
            raise ValueError(f"backend.motion: {exc}") from None
        # the park configuration: where fake robots start and dry runs plan from
        q_park = None
        for seed in self.planner.seeds(self.model.q_home_rad):
            try:
                q_park = solve_ik(self.setup, self.planner.home_pose(), seed)
                break
            except WorldError:
                continue
        if q_park is None:
            raise ValueError(f"backend.geometry.park_xy_m={list(geom.park_xy_m)} is not reachable by {robot_model}")
        self.q_park = q_park
        fake = _plain(fake)
        fake_world = fake.get("world", "push_model")
        if fake_world not in FAKE_WORLDS:
            raise ValueError(f"backend.fake.world={fake_world!r}; choose one of {list(FAKE_WORLDS)}")
        if sensor == "sim" and fake_world != "sim":
            raise ValueError("backend.sensor=sim observes the simulator: it needs backend.fake.world=sim")
        self.path_period_s = float(fake.get("path_period_s", 0.01))
        if not DT_S <= self.path_period_s <= 0.1:
            raise ValueError(f"backend.fake.path_period_s={self.path_period_s} must be in [{DT_S}, 0.1] s")
        # the fake world: material the fake camera sees and fake (or simulated) robots sweep
        self.scene = None
        self.last_scene_info: dict = {}
        if robot == "fake" or sensor in ("fake", "sim"):
            if fake_world == "sim":
                self.scene = self._make_sim(grid, volume_m3, _plain(sim))
            else:
                from sandsim.world.backends.push_model import PushModelWorld

                self.scene = PushModelWorld(grid, volume_m3, keep_lateral=bool(fake.get("keep_lateral", True)))
        self.contact_tol_m = float(fake.get("contact_tol_m", 0.002))
        self.fault_schedule = self._make_fault_schedule(fake.get("faults"), robot, sensor)
        self.fault_log: list[dict] = []   # every fault of this episode (faults.jsonl)
        self._step_faults: list[dict] = []
        self._camera_injection = None
        self.sensor_name = sensor
        self.source = self._make_sensor(sensor, grid, dict(camera or {}), dict(fusion or {}), replay_path,
                                        replay_frame, int(fake.get("seed", 0)))
        self.robot_name = robot
        self.robot = self._make_robot(robot, hostname, realtime, fake, dict(franky or {}))
        self.out_dir: Path | None = None
        self.sweeps_planned = 0
        self.last_plan = None

    def check_initial(self, init: InitialDistribution) -> None:
        if self.scene is not None:  # the fake world the fake robot sweeps
            self.scene.check_initial(init)

    # -- construction helpers ------------------------------------------------------------------
    def _make_sensor(self, sensor, grid, camera, fusion, replay_path, replay_frame, seed):
        from hardware.kinematics import pose_matrix
        from hardware.sensors import DepthHeightMapSource, FakeDepthCamera, RealSenseCamera, ReplaySource
        from tabletop.sensing import pinhole_intrinsics

        if sensor == "sim":
            return _SceneObserver(self.scene)
        T_table_cam = pose_matrix(camera.get("xyz_m", (0.25, 0.25, 0.9)), camera.get("rpy_rad", (np.pi, 0.0, 0.0)))
        frames = int(camera.get("frames", 3))
        checks = {"recover": self.on_fault == "recover", "retakes": camera.get("retakes", 3),
                  "min_valid_fraction": float(camera.get("min_valid_fraction", 0.8))}
        if sensor == "replay":
            return ReplaySource(replay_path, grid, T_table_cam, replay_frame, **fusion)
        if sensor == "realsense":
            cam = RealSenseCamera(int(camera.get("width_px", 640)), int(camera.get("height_px", 480)),
                                  int(camera.get("fps", 30)), camera.get("serial"))
            return DepthHeightMapSource(cam, grid, T_table_cam, frames, **checks, **fusion)
        w, h = int(camera.get("width_px", 320)), int(camera.get("height_px", 240))
        fov = float(camera.get("fov_x_rad", np.radians(60.0)))
        for key, value, ok in (("width_px", w, w >= 1), ("height_px", h, h >= 1), ("fov_x_rad", fov, 0 < fov < np.pi)):
            if not ok:
                raise ValueError(f"backend.camera.{key}={value!r}: need a positive image size and 0 < fov_x_rad < pi")
        K = pinhole_intrinsics(w, h, fov)
        cam = FakeDepthCamera(self.scene.observe, K, T_table_cam, (h, w), float(camera.get("noise_m", 0.001)), seed)
        return DepthHeightMapSource(cam, grid, T_table_cam, frames, **checks, **fusion)

    @staticmethod
    def _make_fault_schedule(node, robot: str, sensor: str):
        """``backend.fake.faults`` (:class:`hardware.faults.FaultSchedule`; ``None``: no injection)."""
        from hardware.faults import CAMERA_FAULTS, ROBOT_FAULTS, FaultSchedule

        schedule = FaultSchedule.from_config(_plain(node) if node is not None else None)
        if schedule is None:
            return None
        for source, fake, kinds in (("robot", robot, ROBOT_FAULTS), ("camera", sensor, CAMERA_FAULTS)):
            if source in schedule.sources() and fake != "fake":
                used = [k for k in schedule.kinds if k in kinds]
                key = "robot" if source == "robot" else "sensor"
                raise ValueError(f"backend.fake.faults.kinds={used} are injected by the fake {source}: they need "
                                 f"backend.{key}=fake (it is {fake})")
        return schedule

    def _make_sim(self, grid, volume_m3, sim: dict):
        """The Taichi simulator as the fake world (``backend.fake.world=sim``): settings are those of
        ``backend=sim`` (``conf/backend/sim.yaml``), under ``backend.sim``."""
        from sandsim.world.backends.sim import SimWorld

        sim_blade_width_m = DEFAULT_SPATULA_WIDTH_M  # execute_tool_path replays a blade this wide

        sim.pop("_target_", None)
        if abs(self.spatula_width_m - sim_blade_width_m) > 1e-9:
            raise ValueError(f"backend.spatula_width_m={self.spatula_width_m} m: the simulator's blade replaying "
                             f"forward kinematics is {sim_blade_width_m} m wide; use that width with fake.world=sim")
        world = SimWorld(grid, volume_m3, **sim)
        self.name = "sim_franka"
        return world

    def _make_robot(self, robot, hostname, realtime, fake, franky):
        from hardware.robots import FakeRobot, FrankyRobot, PandaPyRobot

        if robot == "none":
            return None
        if robot == "fake":
            return FakeRobot(self.model.name, self.q_park, fake.get("fault_at_s"), fake.get("fault_kind", "reflex"),
                             on_motion=self._follow_motion)
        if not hostname:
            raise ValueError(f"backend.robot={robot} needs backend.hostname (the robot's FCI address)")
        if robot == "franky":
            return FrankyRobot(self.model.name, hostname, realtime=bool(realtime), **franky)
        return PandaPyRobot(self.model.name, hostname)

    # -- World API ----------------------------------------------------------------------------
    def set_output_dir(self, path) -> None:
        """Where ``trajectories/sweep_NNN.npz`` go (the episode's run folder)."""
        self.out_dir = Path(path)

    def reset(self, init: InitialDistribution) -> None:
        if self.scene is not None:
            self.scene.reset(init)
        else:
            log.info("hardware reset: observing the material as laid out in the cell")
        self.source.reset()
        self.sweeps_planned = 0
        if self.out_dir is not None and (self.out_dir / "failed.json").is_file():
            # the episode again after it stopped before its first checkpoint: the faults it met stay
            # in its record, and an injected one is not injected again
            self._load_fault_history()
        else:
            self.fault_log = []
            if self.fault_schedule is not None:
                self.fault_schedule.fired.clear()
            if self.out_dir is not None:
                (self.out_dir / FAULTS_FILE).unlink(missing_ok=True)

    def observe(self) -> HeightMap:
        """The sensed height map. A bad depth frame (:class:`hardware.faults.SensorFault`) stops the
        episode with ``on_fault=stop``; with ``recover`` the source re-takes it, and the faults it met
        are recorded (:meth:`observation_info`)."""
        from hardware.faults import SensorFault

        injected, self._camera_injection = self._camera_injection, None
        try:
            hm = self.source.observe()
        except SensorFault as exc:
            self._record({"kind": exc.kind, "source": "camera", "recovered": False, "message": str(exc),
                          "bad_frames": len(getattr(self.source, "last_faults", [])) or 1}, injected)
            raise
        met = getattr(self.source, "last_faults", [])
        if met:
            self._record({"kind": met[0]["kind"], "source": "camera", "recovered": True,
                          "bad_frames": len(met), "kinds": [f["kind"] for f in met],
                          **getattr(self.source, "last_recovery", {})}, injected)
        return hm

    def observation_info(self) -> dict:
        """The faults of the last sweep and its observation (``steps.jsonl``'s ``faults``)."""
        return {"faults": list(self._step_faults)} if self._step_faults else {}

    def summary_info(self) -> dict:
        """``summary.json``'s ``faults``: how many faults the episode met (resumed runs included),
        recovered, stopped it, were injected, and per kind."""
        by_kind: dict[str, int] = {}
        for f in self.fault_log:
            by_kind[f["kind"]] = by_kind.get(f["kind"], 0) + 1
        return {"faults": {"total": len(self.fault_log), "recovered": sum(f["recovered"] for f in self.fault_log),
                           "stopped": sum(not f["recovered"] for f in self.fault_log),
                           "injected": sum(f.get("injected", False) for f in self.fault_log),
                           "by_kind": by_kind, "on_fault": self.on_fault}}

    def _record(self, fault: dict, injection=None) -> None:
        """Add a fault to the episode's record: ``faults.jsonl`` (fsynced) and this sweep's entry."""
        import json
        import os

        rec = {"sweep": self.sweeps_planned, **(injection.to_dict() if injection is not None else {}),
               **fault, "injected": injection is not None, "policy": self.on_fault}
        self.fault_log.append(rec)
        self._step_faults.append(rec)
        if self.out_dir is not None:
            with open(self.out_dir / FAULTS_FILE, "a", encoding="utf-8") as f:
                f.write(json.dumps(rec) + "\n")
                f.flush()
                os.fsync(f.fileno())

    def state(self) -> dict:
        """The sweep count (trajectory files go on numbering from it) and, with a simulated cell,
        the simulator's state; the material itself is sensed afresh on resuming."""
        sim = self.scene.state() if self.scene is not None and hasattr(self.scene, "state") else None
        return {"sweeps_planned": self.sweeps_planned, "scene": sim}

    def restore(self, state) -> None:
        """Resume after an interruption: the cell is as it is now (re-sensed by the episode)."""
        if self.scene is not None and state.get("scene") is not None:
            self.scene.restore(state["scene"])
        self.source.reset()
        self.sweeps_planned = int(state.get("sweeps_planned", 0))
        self._load_fault_history()

    def _load_fault_history(self) -> None:
        """The faults of the earlier runs of this episode (its run folder's ``faults.jsonl``); an
        injected one does not repeat when its sweep is redone, as a real fault would not."""
        import json

        path = None if self.out_dir is None else self.out_dir / FAULTS_FILE
        self.fault_log = []
        if path is not None and path.is_file():
            for line in path.read_text(encoding="utf-8").splitlines():
                try:
                    self.fault_log.append(json.loads(line))
                except json.JSONDecodeError:  # a line cut short by a kill: that write never finished
                    continue
        if self.fault_schedule is not None:
            self.fault_schedule.fired = {f["sweep"] for f in self.fault_log if f.get("injected")}

    def measured_q(self) -> np.ndarray:
        return self.q_park.copy() if self.robot is None else self.robot.measured_q()

    def execute(self, sweep: Sweep) -> dict:
        q_meas = self.measured_q()
        self._step_faults, self._camera_injection = [], None
        planned = self.planner.plan(sweep, q_meas)  # raises PlanningError before any motion
        self.sweeps_planned += 1
        self.last_plan = planned
        traj = planned.trajectory
        path = self._write_trajectory(planned, sweep)
        info = {"dry_run": self.dry_run, "motion_s": traj.duration_s, "motion_plan_ms": 1000 * planned.plan_s,
                **{k: v for k, v in planned.report.items() if k != "duration_s"}}
        if path is not None:
            info["trajectory"] = str(path.relative_to(self.out_dir))
        log.info("sweep %d: %.2f s motion, planned in %.0f ms%s", self.sweeps_planned, traj.duration_s,
                 1000 * planned.plan_s, " (dry run: not sent)" if self.dry_run else "")
        if self.dry_run:
            return info
        # the measured configuration may have moved while planning: re-check the start
        self.planner.validate(planned, self.robot.measured_q())
        self.last_scene_info = {}
        injection = self.fault_schedule.draw(self.sweeps_planned) if self.fault_schedule is not None else None
        if injection is not None and injection.source == "robot":
            self.robot.inject(injection.kind, injection.at_fraction * traj.duration_s)
        try:
            result = self.robot.execute(traj)
        except RobotFault as exc:
            self._robot_fault(exc, injection if injection is not None and injection.source == "robot" else None)
            info["completed"] = False  # the motion stopped part way; the next sweep starts from there
        else:
            if self.scene is not None and self.robot_name != "fake":
                self._follow_motion(result)
            info["tracking_error_max_rad"] = _tracking_error(result)
        if injection is not None and injection.source == "camera":  # the frames of the next observation
            self.source.camera.inject(injection.kind, injection.bad_frames, injection.part)
            self._camera_injection = injection
        info.update({k: v for k, v in self.last_scene_info.items() if k not in info})
        if self._step_faults:
            info["faults"] = list(self._step_faults)
        return info

    def _robot_fault(self, exc, injection) -> None:
        """A robot fault mid-motion: recorded; with ``on_fault=stop`` re-raised (the episode stops),
        with ``recover`` the robot is recovered (:meth:`~hardware.robots.RobotBase.recover`)."""
        fault = {"kind": exc.kind or "robot_error", "source": "robot", "message": str(exc)}
        if self.on_fault == "stop":
            self._record({**fault, "recovered": False}, injection)
            raise exc
        try:
            self.robot.recover()
        except Exception as rexc:  # noqa: BLE001 - a recovery that fails stops the episode
            self._record({**fault, "recovered": False, "recovery_error": f"{type(rexc).__name__}: {rexc}"}, injection)
            raise RobotFault(f"{exc}; recovery failed: {rexc}", kind=exc.kind) from rexc
        self._record({**fault, "recovered": True, "stopped_at_q_rad": [float(v) for v in self.robot.measured_q()]},
                     injection)
        log.warning("sweep %d: %s; robot recovered, the episode goes on", self.sweeps_planned, exc)

    def particles_m(self, spawn_order: bool = True):
        return self.scene.particles_m() if self.scene is not None else None

    def close(self) -> None:
        for part in (self.robot, self.source, self.scene):
            if part is not None:
                try:
                    part.close()
                except Exception as exc:  # closing must not hide the episode's own error
                    log.warning("closing %s failed: %s", type(part).__name__, exc)

    # -- helpers -------------------------------------------------------------------------------
    def _write_trajectory(self, planned, sweep: Sweep) -> Path | None:
        if self.out_dir is None:
            return None
        t = planned.trajectory
        path = self.out_dir / "trajectories" / f"sweep_{self.sweeps_planned:03d}.npz"
        seg_names = list(t.segments)
        atomic_save_npz(path, t=t.t, q=t.q, dq=t.dq, ddq=t.ddq, robot_model=np.array(t.robot_model),
                        segment_names=np.array(seg_names), segment_bounds=np.array([t.segments[n] for n in seg_names]),
                        sweep_start_m=sweep.start_m, sweep_end_m=sweep.end_m, dry_run=np.array(self.dry_run))
        return path

    def _follow_motion(self, result) -> None:
        """Move the fake world along the forward kinematics of the executed joint positions.

        * Simulator (``fake.world=sim``): the blade's pose ``T_table_tool(q)`` — the centre of its
          lower edge and its yaw ``atan2(R_10, R_00)`` (the blade normal, the direction it pushes;
          a flat blade pushes the same either way) — every ``path_period_s`` of the motion is
          replayed by :meth:`sandsim.world.backends.sim.SimWorld.execute_tool_path`, which interpolates
          it linearly at every substep: approach, descent, sweep, lift and retreat all touch (or
          miss) the grains exactly where the arm would.
        * Push model: the blade is in contact while its edge is within ``contact_tol_m`` of the
          sweep height (or of its lowest point, for a grading sweep held higher); the longest
          contact stretch becomes the executed sweep, at the blade height it ran.
        """
        if self.scene is None or len(result.q_measured) == 0:
            return
        q = np.asarray(result.q_measured)
        if hasattr(self.scene, "execute_tool_path"):
            step = max(1, int(round(self.path_period_s / DT_S)))
            idx = np.arange(0, len(q), step)
            if idx[-1] != len(q) - 1:
                idx = np.append(idx, len(q) - 1)
            T = self.setup.tool_pose(q[idx])
            yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
            self.last_scene_info = dict(self.scene.execute_tool_path(np.asarray(result.t_s)[idx], T[:, :3, 3], yaw))
            return
        p = self.setup.tool_position(q)
        z_sweep = self.planner.geometry.sweep_height_m
        z_low = float(p[:, 2].min())  # a grading sweep runs above sweep_height_m by its blade height
        contact = p[:, 2] <= max(z_sweep, z_low) + self.contact_tol_m
        if not contact.any():
            return
        edges = np.flatnonzero(np.diff(np.concatenate([[0], contact.astype(int), [0]])))
        runs = edges.reshape(-1, 2)
        a, b = runs[np.argmax(runs[:, 1] - runs[:, 0])]
        start, end = p[a, :2], p[b - 1, :2]
        if np.linalg.norm(end - start) > 1e-4:
            blade_m = z_low - z_sweep if z_low > z_sweep + self.contact_tol_m else 0.0
            self.last_scene_info = dict(self.scene.execute(Sweep(start, end, self.spatula_width_m,
                                                                 blade_height_m=blade_m)) or {})


class _SceneObserver:
    """``backend.sensor=sim``: the simulator's own virtual depth camera (its point cloud goes through
    :mod:`tabletop.sensing`, the code path real clouds take)."""

    def __init__(self, scene):
        self.scene = scene

    def reset(self) -> None:
        pass

    def observe(self) -> HeightMap:
        return self.scene.observe()

    def close(self) -> None:
        pass


def _tracking_error(result) -> float:
    q_c, q_m = np.asarray(result.q_commanded), np.asarray(result.q_measured)
    if q_c.size == 0 or q_c.shape != q_m.shape:
        return 0.0
    return float(np.abs(q_c - q_m).max())
