"""One small robot protocol, a fake that records what it is given, and adapters for franky-control
and panda-python (vendor packages imported only when an adapter is constructed).

Every adapter shares the fault discipline of :class:`RobotBase`: a connection loss, robot error or
reflex during :meth:`execute` is logged, locks the adapter and raises
:class:`~hardware.errors.RobotFault` (a :class:`~tabletop.errors.WorldError`, so the episode stops and
keeps its metrics). A locked adapter refuses every motion until :meth:`recover` is called by a
person or a script on purpose; nothing is retried automatically.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from hardware.errors import RobotFault
from hardware.faults import ROBOT_FAULTS
from hardware.timing import DT_S, Trajectory

__all__ = ["RobotInterface", "RobotBase", "ExecutionResult", "FakeRobot", "FrankyRobot", "PandaPyRobot",
           "HardwareUnavailable"]

log = logging.getLogger("sandsim.hardware")


class HardwareUnavailable(ValueError):
    """A configured robot or camera cannot be reached or its SDK is missing (refused before motion)."""


@dataclass
class ExecutionResult:
    """What a robot did: commanded and measured joint positions (``(T, 7)``, rad) at times ``t_s``."""

    t_s: np.ndarray
    q_commanded: np.ndarray
    q_measured: np.ndarray
    completed: bool = True


@runtime_checkable
class RobotInterface(Protocol):
    model_name: str

    def measured_q(self) -> np.ndarray: ...

    def execute(self, trajectory: Trajectory) -> ExecutionResult: ...

    def recover(self) -> None: ...

    def close(self) -> None: ...


class RobotBase:
    """Fault lock and logging shared by the adapters; subclasses implement :meth:`_execute`."""

    name = "robot"

    def __init__(self, model_name: str):
        self.model_name = model_name
        self.fault: str | None = None

    def measured_q(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _execute(self, trajectory: Trajectory) -> ExecutionResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def execute(self, trajectory: Trajectory) -> ExecutionResult:
        if self.fault is not None:
            raise RobotFault(f"{self.name} robot is locked after a fault ({self.fault}); call recover() "
                             "explicitly once the cause is cleared")
        if trajectory.robot_model != self.model_name:
            raise RobotFault(f"trajectory planned for {trajectory.robot_model}, robot is {self.model_name}")
        try:
            return self._execute(trajectory)
        except RobotFault as exc:
            self.fault = str(exc)
            log.error("%s robot fault: %s", self.name, exc)
            raise
        except Exception as exc:  # vendor exceptions: network, control, reflex
            self.fault = f"{type(exc).__name__}: {exc}"
            log.error("%s robot fault mid-motion: %s", self.name, self.fault)
            raise RobotFault(f"{self.name} robot stopped mid-motion: {self.fault}") from exc

    def recover(self) -> None:
        """Clear the fault lock (and the robot's error state where the robot has one)."""
        log.warning("%s robot: explicit recovery from %s", self.name, self.fault)
        self._recover()
        self.fault = None

    def _recover(self) -> None:
        pass

    def close(self) -> None:
        pass


class FakeRobot(RobotBase):
    """A robot that tracks perfectly and records every trajectory it is given.

    Args:
        model_name: robot model the fake pretends to be.
        q_init_rad: initial joint positions.
        fault_at_s: if set, the next motion stops at this time into it with ``fault_kind``
            (``"reflex"``, ``"connection"`` or ``"robot_error"``), for testing error handling.
        on_motion: called with the executed :class:`ExecutionResult` (the fake world follows it).

    Later motions are faulted through :meth:`inject` (the fault schedule of
    :class:`hardware.faults.FaultSchedule`, driven by the hardware world sweep by sweep).
    """

    name = "fake"
    FAULTS = ROBOT_FAULTS

    def __init__(self, model_name: str, q_init_rad, fault_at_s: float | None = None, fault_kind: str = "reflex",
                 on_motion=None):
        super().__init__(model_name)
        self.q = np.asarray(q_init_rad, dtype=float).copy()
        if fault_kind not in self.FAULTS:
            raise ValueError(f"fault_kind={fault_kind!r}; choose one of {self.FAULTS}")
        self.fault_at_s = fault_at_s
        self.fault_kind = fault_kind
        self.commands: list[Trajectory] = []
        self.on_motion = on_motion

    def inject(self, kind: str, at_s: float) -> None:
        """Fault the next motion ``at_s`` seconds into it with ``kind`` (one of :attr:`FAULTS`)."""
        if kind not in self.FAULTS:
            raise ValueError(f"fault_kind={kind!r}; choose one of {self.FAULTS}")
        self.fault_at_s, self.fault_kind = float(at_s), kind

    def measured_q(self) -> np.ndarray:
        return self.q.copy()

    def _execute(self, trajectory: Trajectory) -> ExecutionResult:
        self.commands.append(trajectory)
        if np.abs(trajectory.q[0] - self.q).max() > 1e-3:
            raise RobotFault("fake robot: the first command is not the current configuration "
                             "(libfranka would reject it: start pose invalid)")
        n = len(trajectory.t)
        stop = n
        if self.fault_at_s is not None:
            stop = min(n, int(round(self.fault_at_s / DT_S)) + 1)
        res = ExecutionResult(trajectory.t[:stop].copy(), trajectory.q[:stop].copy(), trajectory.q[:stop].copy(),
                              stop == n)
        self.q = res.q_measured[-1].copy()
        if self.on_motion is not None:
            self.on_motion(res)
        if stop < n:
            kind, self.fault_at_s = self.fault_kind, None
            raise RobotFault(f"fake robot: {kind} at t = {res.t_s[-1]:.3f} s into the motion", kind=kind)
        return res


class FrankyRobot(RobotBase):
    """franky-control adapter (FR3 with libfranka 0.21; the Panda through franky's libfranka 0.9 build).

    The 1 kHz trajectory is streamed as joint waypoints every ``waypoint_period_s`` with their
    velocities and a minimum segment time equal to the period, so franky's Ruckig generator
    (jerk-limited) reproduces our timing between waypoints; the commanded and measured positions of
    every control cycle are recorded by a motion callback.
    """

    name = "franky"

    def __init__(self, model_name: str, hostname: str, waypoint_period_s: float = 0.01,
                 relative_dynamics_factor: float = 1.0, realtime: bool = True):
        super().__init__(model_name)
        try:
            import franky
        except ImportError as exc:
            raise HardwareUnavailable("backend.robot=franky needs franky-control (pip install 'sandsim[franka]')"
                                      ) from exc
        self._franky = franky
        cfg = franky.RealtimeConfig.Enforce if realtime else franky.RealtimeConfig.Ignore
        try:
            self._robot = franky.Robot(hostname, realtime_config=cfg)
        except Exception as exc:
            raise HardwareUnavailable(f"backend.robot=franky: cannot connect to a Franka at "
                                      f"backend.hostname={hostname!r}: {exc}") from None
        self._robot.relative_dynamics_factor = relative_dynamics_factor
        self.period_steps = max(1, int(round(waypoint_period_s / DT_S)))
        self.hostname = hostname

    def measured_q(self) -> np.ndarray:
        # libfranka checks a motion's first command against the desired configuration q_d (the last
        # commanded one), which also does not sag with tracking error; plan from it
        return np.array(self._robot.state.q_d, dtype=float)

    def _execute(self, trajectory: Trajectory) -> ExecutionResult:
        f = self._franky
        idx = list(range(self.period_steps, len(trajectory.t), self.period_steps))
        if idx[-1] != len(trajectory.t) - 1:
            idx.append(len(trajectory.t) - 1)
        waypoints = []
        prev = 0
        for k in idx:
            waypoints.append(f.JointWaypoint(f.JointState(trajectory.q[k], trajectory.dq[k]),
                                             minimum_time=f.Duration(int(round((k - prev) * DT_S * 1000)))))
            prev = k
        motion = f.JointWaypointMotion(waypoints)
        t_log, q_cmd, q_meas = [], [], []
        lock = threading.Lock()

        def record(state, dt, rel_time, abs_time, signal):
            with lock:
                t_log.append(rel_time.to_sec() if hasattr(rel_time, "to_sec") else float(rel_time))
                q_cmd.append(np.array(signal.q, dtype=float))
                q_meas.append(np.array(state.q, dtype=float))

        motion.register_callback(record)
        self._robot.move(motion)
        with lock:
            return ExecutionResult(np.array(t_log), np.array(q_cmd), np.array(q_meas), True)

    def _recover(self) -> None:
        self._robot.recover_from_errors()


class PandaPyRobot(RobotBase):
    """panda-python adapter (Panda, libfranka 0.9.2): streams the trajectory through panda_py's 1 kHz
    joint-position controller context, one sample per control tick."""

    name = "panda_py"

    def __init__(self, model_name: str, hostname: str):
        super().__init__(model_name)
        try:
            import panda_py
            import panda_py.controllers
        except ImportError as exc:
            raise HardwareUnavailable("backend.robot=panda_py needs panda-python (pip install 'sandsim[franka]')"
                                      ) from exc
        self._pp = panda_py
        try:
            self._panda = panda_py.Panda(hostname)
        except Exception as exc:
            raise HardwareUnavailable(f"backend.robot=panda_py: cannot connect to a Panda at "
                                      f"backend.hostname={hostname!r}: {exc}") from None
        self.hostname = hostname

    def measured_q(self) -> np.ndarray:
        return np.array(self._panda.get_state().q_d, dtype=float)  # see FrankyRobot.measured_q

    def _execute(self, trajectory: Trajectory) -> ExecutionResult:
        ctrl = self._pp.controllers.JointPosition()
        self._panda.start_controller(ctrl)
        n = len(trajectory.t)
        q_cmd, q_meas = [], []
        try:
            with self._panda.create_context(frequency=1.0 / DT_S, max_iter=n) as ctx:
                k = 0
                while ctx.ok() and k < n:
                    ctrl.set_control(trajectory.q[k], trajectory.dq[k])
                    q_cmd.append(trajectory.q[k].copy())
                    q_meas.append(np.array(self._panda.q, dtype=float))
                    k += 1
        finally:
            self._panda.stop_controller()
        self._panda.raise_error()
        done = len(q_cmd) == n
        if not done:
            raise RobotFault(f"panda_py: control loop ended after {len(q_cmd)} of {n} samples")
        return ExecutionResult(trajectory.t[:len(q_cmd)].copy(), np.array(q_cmd), np.array(q_meas), done)

    def _recover(self) -> None:
        self._panda.recover()
