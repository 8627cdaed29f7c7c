"""Checks a sampled trajectory must pass before it may be sent to a robot.

Every check raises :class:`~hardware.errors.ValidationError` naming the limit, the joint (1-based)
or the tool, and the time of the worst violation. Checked, with ``dt = 1 ms``:

* joint positions within ``[q_min, q_max]``;
* velocity, acceleration and jerk within the model's limits (times ``margin``), both for the
  trajectory's ``dq``/``ddq`` and for the finite differences of what the robot actually receives
  (``diff(q)/dt``, ``diff(q, 2)/dt^2``, jerk ``diff(ddq)/dt`` and ``diff(q, 3)/dt^3``);
* rest at both ends (zero velocity and acceleration, as libfranka requires);
* the first sample equals the measured configuration (libfranka refuses anything else);
* the tool's Cartesian speed (finite differences of forward kinematics) within the model's limit,
  and within the configured sweep speed on the sweep segment;
* on the sweep segment, forward kinematics stays within ``line_tol_m`` of the straight line at the
  sweep height, with the blade vertical and at its yaw within ``angle_tol_rad``;
* the tool stays inside the workspace envelope and every joint frame stays above the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hardware.errors import ValidationError
from hardware.kinematics import ArmSetup
from hardware.timing import DT_S, Trajectory

__all__ = ["SweepSpec", "Envelope", "validate_trajectory"]


@dataclass(frozen=True)
class SweepSpec:
    """What the sweep segment must do: the line ``start_m -> end_m`` at ``height_m``, the blade yaw,
    and the speed limit (table frame)."""

    start_m: np.ndarray
    end_m: np.ndarray
    height_m: float
    yaw_rad: float
    speed_max_mps: float


@dataclass(frozen=True)
class Envelope:
    """Box the tool must stay in (table frame, metres) and the lowest height a joint frame may reach."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    z_m: tuple[float, float]
    joint_z_min_m: float = 0.02


def _check_abs(limit: str, values: np.ndarray, bound: np.ndarray, unit: str, t0_index: float = 0.0):
    """Raise for the worst ``|values[k, j]| > bound[j]``; the time of sample ``k`` is ``(k + t0) dt``."""
    if values.size == 0:
        return
    ratio = np.abs(values) / bound
    k, j = np.unravel_index(np.argmax(ratio), ratio.shape)
    if ratio[k, j] > 1.0:
        raise ValidationError(limit, int(j) + 1, (k + t0_index) * DT_S, values[k, j], bound[j], unit)


def validate_trajectory(traj: Trajectory, setup: ArmSetup, q_measured, *, sweep: SweepSpec | None = None,
                        envelope: Envelope | None = None, margin: float = 1.0, start_tol_rad: float = 1e-3,
                        line_tol_m: float = 1e-3, angle_tol_rad: float = np.radians(1.0),
                        rest_tol: float = 1e-6) -> dict:
    """Validate ``traj``; returns a dict of the worst value/limit ratios (all <= 1 when it passes)."""
    m = setup.model
    q, dq, ddq = np.asarray(traj.q), np.asarray(traj.dq), np.asarray(traj.ddq)
    if q.ndim != 2 or q.shape[1] != 7 or dq.shape != q.shape or ddq.shape != q.shape or len(q) < 4:
        raise ValidationError("shape", None, 0.0, q.shape[0] if q.ndim else 0, 4, "samples")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq))):
        raise ValidationError("finite", None, 0.0, np.nan, 0.0, "")
    if traj.robot_model != m.name:
        raise ValidationError(f"robot model ({traj.robot_model} planned, {m.name} connected)", None, 0.0, 0, 0, "")
    t = np.asarray(traj.t)
    if len(t) != len(q) or np.any(np.abs(np.diff(t) - DT_S) > 1e-9):
        raise ValidationError("sample period", None, 0.0, float(np.max(np.abs(np.diff(t)))), DT_S, "s")
    q_meas = np.asarray(q_measured, dtype=float)
    _check_abs("start at the measured configuration", (q[:1] - q_meas), np.full(7, start_tol_rad), "rad")
    # position limits
    below = m.q_min_rad - q
    above = q - m.q_max_rad
    over = np.maximum(below, above)
    k, j = np.unravel_index(np.argmax(over), over.shape)
    if over[k, j] > 0:
        raise ValidationError("position", int(j) + 1, k * DT_S, q[k, j], m.q_max_rad[j] if above[k, j] > 0
                              else m.q_min_rad[j], "rad")
    vmax, amax, jmax = margin * m.dq_max_radps, margin * m.ddq_max_radps2, margin * m.dddq_max_radps3
    _check_abs("velocity", dq, vmax, "rad/s")
    _check_abs("velocity (finite difference of q)", np.diff(q, axis=0) / DT_S, vmax, "rad/s", 0.5)
    _check_abs("acceleration", ddq, amax, "rad/s^2")
    _check_abs("acceleration (finite difference of q)", np.diff(q, 2, axis=0) / DT_S**2, amax, "rad/s^2", 1.0)
    _check_abs("jerk", np.diff(ddq, axis=0) / DT_S, jmax, "rad/s^3", 0.5)
    _check_abs("jerk (finite difference of q)", np.diff(q, 3, axis=0) / DT_S**3, jmax, "rad/s^3", 1.5)
    for name, idx in (("start", 0), ("end", len(q) - 1)):
        _check_abs(f"rest at the {name} (velocity)", dq[idx:idx + 1], np.full(7, rest_tol), "rad/s", idx)
        _check_abs(f"rest at the {name} (acceleration)", ddq[idx:idx + 1], np.full(7, rest_tol), "rad/s^2", idx)
    # Cartesian checks on forward kinematics
    frames = setup.frames_in_table(q)
    p = frames[:, 8, :3, 3]
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / DT_S
    _check_abs("Cartesian speed", speed[:, None], np.array([margin * m.cartesian_speed_max_mps]), "m/s", 0.5)
    report = {"max_velocity_ratio": float(np.max(np.abs(dq) / m.dq_max_radps)),
              "max_acceleration_ratio": float(np.max(np.abs(ddq) / m.ddq_max_radps2)),
              "max_jerk_ratio": float(np.max(np.abs(np.diff(ddq, axis=0) / DT_S) / m.dddq_max_radps3)),
              "max_tool_speed_mps": float(speed.max())}
    if envelope is not None:
        for axis, (lo, hi), nm in ((0, envelope.x_m, "x"), (1, envelope.y_m, "y"), (2, envelope.z_m, "z")):
            out = np.maximum(lo - p[:, axis], p[:, axis] - hi)
            k = int(np.argmax(out))
            if out[k] > 0:
                raise ValidationError(f"workspace ({nm} in [{lo:.3f}, {hi:.3f}] m)", None, k * DT_S, p[k, axis],
                                      hi if p[k, axis] > hi else lo, "m")
        jz = frames[:, 2:8, 2, 3]  # joint frames 3..7 and the flange (1 and 2 sit on the base)
        k, j = np.unravel_index(np.argmin(jz), jz.shape)
        if jz[k, j] < envelope.joint_z_min_m:
            raise ValidationError(f"table clearance (frame {j + 3} above z = {envelope.joint_z_min_m} m)",
                                  int(j) + 3, k * DT_S, jz[k, j], envelope.joint_z_min_m, "m")
    if sweep is not None:
        if "sweep" not in traj.segments:
            raise ValidationError("sweep segment missing", None, 0.0, 0, 0, "")
        a, b = traj.segments["sweep"]
        ps = p[a:b + 1]
        s0, s1 = np.asarray(sweep.start_m, float), np.asarray(sweep.end_m, float)
        L = float(np.linalg.norm(s1 - s0))
        d = (s1 - s0) / L
        nrm = np.array([-d[1], d[0]])
        rel = ps[:, :2] - s0
        along = rel @ d
        lateral = rel @ nrm
        vertical = ps[:, 2] - sweep.height_m
        off_axis = np.maximum(-along, along - L).clip(min=0)
        dev = np.sqrt(lateral**2 + vertical**2 + off_axis**2)
        k = int(np.argmax(dev))
        report["max_line_deviation_m"] = float(dev[k])
        if dev[k] > line_tol_m:
            raise ValidationError("line deviation (forward kinematics off the straight sweep)", None,
                                  (a + k) * DT_S, dev[k], line_tol_m, "m")
        # the sweep must actually cover the line from end to end
        for nm, val, target in (("start", along[0], 0.0), ("end", along[-1], L)):
            if abs(val - target) > line_tol_m:
                raise ValidationError(f"line deviation (sweep {nm})", None, (a if nm == "start" else b) * DT_S,
                                      val - target, line_tol_m, "m")
        R = frames[a:b + 1, 8, :3, :3]
        tilt = np.arccos(np.clip(-R[:, 2, 2], -1.0, 1.0))
        yaw_err = np.abs((np.arctan2(R[:, 1, 0], R[:, 0, 0]) - sweep.yaw_rad + np.pi) % (2 * np.pi) - np.pi)
        for nm, err in (("blade tilt", tilt), ("blade yaw", yaw_err)):
            k = int(np.argmax(err))
            if err[k] > angle_tol_rad:
                raise ValidationError(nm, None, (a + k) * DT_S, err[k], angle_tol_rad, "rad")
        sp = speed[a:b] if b > a else speed[:0]
        if sp.size:
            k = int(np.argmax(sp))
            bound = sweep.speed_max_mps * 1.01
            report["max_sweep_speed_mps"] = float(sp[k])
            if sp[k] > bound:
                raise ValidationError("sweep speed", None, (a + k + 0.5) * DT_S, sp[k], bound, "m/s")
    return report
