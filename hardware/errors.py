"""Errors of the hardware backend. All are :class:`tabletop.errors.WorldError`, so an episode that meets
one stops safely and keeps the metrics it has written so far."""

from __future__ import annotations

from tabletop.errors import WorldError

__all__ = ["HardwareError", "PlanningError", "UnreachableError", "ValidationError", "RobotFault"]


class HardwareError(WorldError):
    """Anything that stops the hardware backend."""


class PlanningError(HardwareError):
    """A sweep cannot be turned into a trajectory (outside the workspace, IK failed, toppra infeasible).
    Raised before anything moves."""


class UnreachableError(PlanningError):
    """A tool pose has no inverse-kinematics solution within the joint limits on the current branch."""


class ValidationError(PlanningError):
    """A sampled trajectory breaks a limit; it is never sent.

    Attributes:
        limit: which check failed (e.g. ``"velocity"``, ``"jerk"``, ``"line_deviation"``).
        joint: 1-based joint number, or ``None`` for Cartesian checks.
        time_s: time into the trajectory of the (first) worst violation.
        value, bound: the offending value and the limit, in the check's units.
    """

    def __init__(self, limit: str, joint: int | None, time_s: float, value: float, bound: float, unit: str):
        self.limit, self.joint, self.time_s = limit, joint, float(time_s)
        self.value, self.bound, self.unit = float(value), float(bound), unit
        where = f"joint {joint}" if joint is not None else "tool"
        super().__init__(f"trajectory refused: {limit} limit broken at {where}, t = {self.time_s:.3f} s: "
                         f"|{self.value:.6g}| {unit} > {self.bound:.6g} {unit}")


class RobotFault(HardwareError):
    """The robot stopped mid-motion (connection loss, robot error, reflex). The robot adapter is then
    locked until :meth:`recover` is called explicitly; nothing is retried automatically.

    ``kind`` names the fault where it is known (:data:`hardware.faults.ROBOT_FAULTS`), else ``None``."""

    def __init__(self, message: str, kind: str | None = None):
        self.kind = kind
        super().__init__(message)
