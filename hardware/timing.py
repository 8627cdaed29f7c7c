"""Time parameterisation: toppra under scaled joint limits and a Cartesian speed limit, then
FIR smoothing for bounded jerk, sampled at 1 kHz.

For one rest-to-rest segment with joint samples ``q_k`` and tool positions ``p_k``:

1. Path parameter ``s`` = cumulative ``sqrt(|dq|^2 + |dp|^2)`` (strictly increasing for every
   segment kind); a cubic spline ``q(s)`` through the samples (toppra ``SplineInterpolator``).
2. The Cartesian speed limit is a first-order constraint: the spline carries an eighth coordinate,
   the tool's arc length ``c(s)``, whose "joint" velocity and acceleration limits are the
   Cartesian speed and acceleration limits, so ``|c'(s)| sdot <= v_max`` is an ordinary
   ``JointVelocityConstraint`` row.
3. TOPP-RA (Pham & Pham, IEEE T-RO 2018) gives the time-optimal ``sdot(s)`` on a grid with
   ``sdot = 0`` at both ends under the scaled limits. Between grid points ``sddot`` is constant, so
   ``t`` and ``sdot(t)`` follow exactly (``dt_i = 2 ds_i / (sdot_i + sdot_{i+1})``).
4. toppra has no jerk limits. ``sdot(t)`` is filtered by two moving averages of ``tau_1`` and
   ``tau_2`` seconds (FIR smoothing of Biagiotti & Melchiorri, *FIR filters for online trajectory
   planning with time- and frequency-domain specifications*, Control Eng. Practice 2012): the
   path acceleration keeps its bound, becomes continuous, and the path jerk is bounded by
   ``2 sddot_max / tau_1``; each filter lengthens the segment by its width and keeps
   ``sdot = sddot = 0`` at both ends. The result is rescaled so that ``s`` ends exactly at the
   path's length (the exact end is a sample).
5. ``q = q(s(t))``, ``dq = q'(s) sdot``, ``ddq = q''(s) sdot^2 + q'(s) sddot``.

The smoothing moves ``sdot`` a few tens of milliseconds against the state-dependent bounds, so
the joint limits given to toppra are scaled (about half), and :mod:`hardware.validate` checks the
sampled result against the robot's real limits before it is ever sent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hardware.errors import PlanningError

__all__ = ["Trajectory", "TimingLimits", "parameterize_segment", "concatenate", "DT_S"]

#: Control period of the Franka interface, seconds (1 kHz).
DT_S = 0.001


@dataclass
class Trajectory:
    """A joint trajectory sampled every :data:`DT_S`: ``t`` (T,), ``q``, ``dq``, ``ddq`` (T, 7).

    ``segments`` maps a segment name to its ``[first, last]`` sample index.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    robot_model: str
    segments: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class TimingLimits:
    """Limits given to toppra (already scaled), per joint, plus Cartesian ones."""

    dq_max_radps: np.ndarray
    ddq_max_radps2: np.ndarray
    cartesian_accel_max_mps2: float
    filter_s: tuple[float, float] = (0.02, 0.01)
    gridpoints: int = 60


def _toppra_sdot(s_nodes, waypoints, vlim, alim, gridpoints) -> tuple[np.ndarray, np.ndarray, object]:
    import logging

    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    logging.getLogger("toppra").setLevel(logging.WARNING)  # toppra logs every solve at INFO
    path = ta.SplineInterpolator(s_nodes, waypoints)
    grid = np.linspace(0.0, s_nodes[-1], gridpoints)
    pc_vel = constraint.JointVelocityConstraint(vlim)
    pc_acc = constraint.JointAccelerationConstraint(alim)
    instance = algo.TOPPRA([pc_vel, pc_acc], path, gridpoints=grid, parametrizer="ParametrizeSpline")
    instance.compute_parameterization(0.0, 0.0)
    data = instance.problem_data
    if data.return_code != algo.ParameterizationReturnCode.Ok or data.sd_vec is None:
        raise PlanningError(f"toppra could not time-parameterise the path ({data.return_code})")
    return grid, np.asarray(data.sd_vec, dtype=float).reshape(-1), path


def parameterize_segment(q_samples: np.ndarray, p_samples: np.ndarray, speed_max_mps: float,
                         limits: TimingLimits, robot_model: str, name: str = "segment") -> Trajectory | None:
    """Rest-to-rest trajectory through ``q_samples`` (N, 7) with tool positions ``p_samples`` (N, 3).

    Returns ``None`` for a segment that does not move.
    """
    q_samples = np.asarray(q_samples, dtype=float)
    p_samples = np.asarray(p_samples, dtype=float)
    dq = np.linalg.norm(np.diff(q_samples, axis=0), axis=1)
    dp = np.linalg.norm(np.diff(p_samples, axis=0), axis=1)
    ds = np.sqrt(dq**2 + dp**2)
    if ds.sum() < 1e-9:
        return None
    keep = np.concatenate([[True], ds > 1e-12])
    q_samples, p_samples = q_samples[keep], p_samples[keep]
    s_nodes = np.concatenate([[0.0], np.cumsum(ds[ds > 1e-12])])
    c_nodes = np.concatenate([[0.0], np.cumsum(dp[ds > 1e-12])])
    if len(s_nodes) < 3:  # a spline through two points: add the midpoint
        s_nodes = np.array([0.0, s_nodes[-1] / 2, s_nodes[-1]])
        q_samples = np.stack([q_samples[0], q_samples.mean(axis=0), q_samples[-1]])
        c_nodes = np.array([0.0, c_nodes[-1] / 2, c_nodes[-1]])
    way = np.column_stack([q_samples, c_nodes])
    vlim = np.append(limits.dq_max_radps, speed_max_mps)
    alim = np.append(limits.ddq_max_radps2, limits.cartesian_accel_max_mps2)
    grid, sd, path = _toppra_sdot(s_nodes, way, vlim, alim, limits.gridpoints)
    sd = np.maximum(sd, 0.0)
    # exact time law of the piecewise-constant-acceleration profile
    h = np.diff(grid)
    denom = sd[:-1] + sd[1:]
    if np.any(denom <= 0):
        raise PlanningError(f"toppra returned a stalled velocity profile on segment '{name}'")
    t_nodes = np.concatenate([[0.0], np.cumsum(2 * h / denom)])
    n = int(np.ceil(t_nodes[-1] / DT_S))
    t = np.arange(n + 1) * DT_S
    sdot = np.interp(t, t_nodes, sd)
    sdot[-1] = 0.0
    for width_s in limits.filter_s:
        k = max(1, int(round(width_s / DT_S)))
        sdot = np.convolve(sdot, np.full(k, 1.0 / k), mode="full")
    # integrate (trapezoid) and rescale so that s ends exactly at the path length
    s = np.concatenate([[0.0], np.cumsum(0.5 * (sdot[1:] + sdot[:-1]) * DT_S)])
    scale = grid[-1] / s[-1]
    s *= scale
    sdot *= scale
    s[-1] = grid[-1]
    sddot = np.gradient(sdot, DT_S)
    sddot[0] = sddot[-1] = 0.0
    sdot[0] = sdot[-1] = 0.0
    d0 = path(s)[:, :7]
    d1 = path(s, 1)[:, :7]
    d2 = path(s, 2)[:, :7]
    q = d0
    dqt = d1 * sdot[:, None]
    ddqt = d2 * (sdot**2)[:, None] + d1 * sddot[:, None]
    q[0], q[-1] = q_samples[0], q_samples[-1]
    tt = np.arange(len(s)) * DT_S
    return Trajectory(tt, q, dqt, ddqt, robot_model, {name: [0, len(s) - 1]})


def concatenate(parts: list[Trajectory], robot_model: str) -> Trajectory:
    """Join rest-to-rest trajectories end to start (the shared rest sample appears once)."""
    qs, dqs, ddqs, segments = [], [], [], {}
    offset = 0
    for k, p in enumerate(parts):
        first = 0 if k == 0 else 1
        qs.append(p.q[first:])
        dqs.append(p.dq[first:])
        ddqs.append(p.ddq[first:])
        for name, (a, b) in p.segments.items():
            segments[name] = [max(offset + a - (0 if k == 0 else 1), 0), offset + b - (0 if k == 0 else 1)]
        offset += len(p.q) - first
    q = np.concatenate(qs)
    return Trajectory(np.arange(len(q)) * DT_S, q, np.concatenate(dqs), np.concatenate(ddqs), robot_model, segments)
