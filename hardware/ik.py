"""Inverse kinematics along a densely sampled tool path, on one consistent branch.

Method: damped least squares (Wampler 1986; Nakamura & Hanafusa 1986; Buss 2004, Eq. 11)
seeded from the previous path sample, with a null-space pull towards a rest posture:

    dq = J^T (J J^T + lambda^2 I)^-1 e  +  (I - J^+ J) k_0 (q_rest - q),

``e = [p_d - p; 1/2 sum_k n_k x n_dk]`` (position error and the axis-angle-like orientation error
of Siciliano et al., *Robotics*, Eq. 3.85, ``n_k`` the columns of the rotation matrices), joints
clamped into their limits after every step.

Why this method: the 7-joint arm is redundant, so a closed form (e.g. He & Liu 2021) needs a free
parameter and a branch choice per sample; along a path sampled every few millimetres the previous
solution is already within a millimetre-scale step of the next, so DLS converges in one to three
Newton steps and, because each step is small and continuous, stays on the branch it started on.
Branch continuity is checked explicitly (no joint may jump more than ``max_step_rad`` between
samples). The null-space term keeps the redundancy resolution deterministic and away from the
joint limits. Joint limits are hard (clamping); a pose that cannot be reached within them is
refused with :class:`~hardware.errors.UnreachableError`.
"""

from __future__ import annotations

import numpy as np

from hardware.errors import UnreachableError
from hardware.kinematics import ArmSetup

__all__ = ["pose_error", "solve_ik", "track_path"]


def pose_error(T: np.ndarray, T_d: np.ndarray) -> np.ndarray:
    """6-vector ``[p_d - p; 1/2 sum_k n_k x n_dk]`` (metres, radians for small errors)."""
    e = np.empty(6)
    e[:3] = T_d[:3, 3] - T[:3, 3]
    e[3:] = 0.5 * np.cross(T[:3, :3].T, T_d[:3, :3].T).sum(axis=0)
    return e


def solve_ik(setup: ArmSetup, T_d: np.ndarray, q_seed, q_rest=None, *, damping: float = 0.02,
             nullspace_gain: float = 0.1, max_iter: int = 200, tol_m: float = 2e-5, tol_rad: float = 2e-4,
             limit_margin_rad: float = 0.02, max_step_rad: float = 0.2, accept_m: float = 5e-4,
             accept_rad: float = 5e-3) -> np.ndarray:
    """One pose: iterate DLS from ``q_seed`` until the error is below ``tol_m`` / ``tol_rad``.

    Near the edge of the reachable set (an outstretched elbow against its limit) the iteration can
    stall a fraction of a millimetre short; a solution within ``accept_m`` / ``accept_rad`` is then
    accepted (validation still holds the sweep line to 1 mm). Raises :class:`UnreachableError`
    otherwise.
    """
    m = setup.model
    lo = m.q_min_rad + limit_margin_rad
    hi = m.q_max_rad - limit_margin_rad
    q = np.clip(np.asarray(q_seed, dtype=float).copy(), lo, hi)
    q_rest = m.q_home_rad if q_rest is None else np.asarray(q_rest, dtype=float)
    lam2 = damping**2
    e = np.full(6, np.inf)
    for _ in range(max_iter):
        T, J = setup.pose_and_jacobian(q)
        e = pose_error(T, T_d)
        if np.linalg.norm(e[:3]) < tol_m and np.linalg.norm(e[3:]) < tol_rad:
            return q
        JJt = J @ J.T
        dq = J.T @ np.linalg.solve(JJt + lam2 * np.eye(6), e)
        # null-space projector of the undamped pseudo-inverse
        J_pinv = J.T @ np.linalg.solve(JJt + 1e-9 * np.eye(6), np.eye(6))
        dq += (np.eye(7) - J_pinv @ J) @ (nullspace_gain * (q_rest - q))
        n = np.abs(dq).max()
        if n > max_step_rad:
            dq *= max_step_rad / n
        q = np.clip(q + dq, lo, hi)
    if np.linalg.norm(e[:3]) < accept_m and np.linalg.norm(e[3:]) < accept_rad:
        return q
    p = T_d[:3, 3]
    raise UnreachableError(
        f"unreachable tool pose at table position ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m for robot model "
        f"{m.name}: inverse kinematics left {1000 * np.linalg.norm(e[:3]):.2f} mm / "
        f"{np.degrees(np.linalg.norm(e[3:])):.2f} deg of error within the joint limits")


def track_path(setup: ArmSetup, poses: np.ndarray, q_start, *, max_step_rad: float = 0.15,
               **ik_kwargs) -> np.ndarray:
    """IK for every pose of a dense path ``(N, 4, 4)``, each seeded from the previous solution.

    ``q_start`` is the solution at ``poses[0]`` (or a seed for it). Returns ``(N, 7)``.
    Raises :class:`UnreachableError` on a pose without a solution or a branch jump.
    """
    poses = np.asarray(poses, dtype=float)
    qs = np.empty((len(poses), 7))
    q = np.asarray(q_start, dtype=float)
    q_rest = ik_kwargs.pop("q_rest", None)
    for k, T_d in enumerate(poses):
        q_new = solve_ik(setup, T_d, q, q_rest=q_rest if q_rest is not None else q, **ik_kwargs)
        if k > 0 and np.abs(q_new - q).max() > max_step_rad:
            j = int(np.argmax(np.abs(q_new - q)))
            p = T_d[:3, 3]
            raise UnreachableError(
                f"inverse kinematics left its branch near table position ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m: "
                f"joint {j + 1} jumped {np.degrees(abs(q_new[j] - q[j])):.1f} deg between path samples")
        qs[k] = q_new
        q = q_new
    return qs
