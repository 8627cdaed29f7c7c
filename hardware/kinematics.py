"""Franka kinematics from configuration: modified-DH forward kinematics, the tool-point Jacobian,
and the fixed transforms that place the arm in the table frame.

Frames and transforms (4 x 4 homogeneous, metres):

* ``T_base_i(q) = prod_{k<=i} RotX(alpha_k) TransX(a_k) RotZ(q_k) TransZ(d_k)`` — Craig's modified
  DH convention (J. J. Craig, *Introduction to Robotics*, 3rd ed., Sec. 3.4), the one Franka
  documents; the flange is one more ``TransZ(d_flange)`` after joint 7.
* ``T_table_tool(q) = T_table_base . T_base_flange(q) . T_flange_tool``: the table frame is the
  workspace frame of :mod:`tabletop.heightmap`; ``T_table_base`` is the calibrated base pose and
  ``T_flange_tool`` the spatula (both from configuration).
* The geometric Jacobian of the tool point (Siciliano et al., *Robotics*, Eq. 3.30): column ``i`` is
  ``[z_i x (p_tool - p_i); z_i]`` with ``z_i, p_i`` the axis and origin of joint frame ``i``.

Robot models live in ``conf/robot_model/<name>.yaml`` (``fer`` = Panda, ``fr3``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["RobotModel", "ArmSetup", "load_robot_model", "available_robot_models", "pose_matrix",
           "rot_x", "rot_z", "rpy_matrix"]

_MODEL_DIR = Path(__file__).resolve().parent.parent / "conf" / "robot_model"


def available_robot_models() -> list[str]:
    """Names of the robot models in ``conf/robot_model/``."""
    return sorted(p.stem for p in _MODEL_DIR.glob("*.yaml"))


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rpy_matrix(rpy_rad) -> np.ndarray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` for ``rpy_rad = (roll, pitch, yaw)`` (URDF convention)."""
    r, p, y = (float(v) for v in rpy_rad)
    cp, sp = np.cos(p), np.sin(p)
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    return rot_z(y) @ ry @ rot_x(r)


def pose_matrix(xyz_m=(0.0, 0.0, 0.0), rpy_rad=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A 4 x 4 transform from a translation (metres) and roll-pitch-yaw (radians)."""
    xyz = np.asarray(xyz_m, dtype=float).reshape(-1)
    rpy = np.asarray(rpy_rad, dtype=float).reshape(-1)
    if xyz.shape != (3,) or rpy.shape != (3,) or not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(rpy))):
        raise ValueError(f"a pose needs finite xyz_m (3 values) and rpy_rad (3 values), got {xyz_m!r}, {rpy_rad!r}")
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


@dataclass(frozen=True)
class RobotModel:
    """A 7-joint arm's modified-DH chain and limits (radians, seconds, metres)."""

    name: str
    dh: np.ndarray            # (7, 3): a_m, d_m, alpha_rad per joint
    flange_d_m: float
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    dq_max_radps: np.ndarray
    ddq_max_radps2: np.ndarray
    dddq_max_radps3: np.ndarray
    cartesian_speed_max_mps: float
    cartesian_accel_max_mps2: float
    cartesian_jerk_max_mps3: float
    q_home_rad: np.ndarray

    @classmethod
    def from_dict(cls, d: dict, source: str = "robot model") -> "RobotModel":
        keys = ["name", "dh", "flange_d_m", "q_min_rad", "q_max_rad", "dq_max_radps", "ddq_max_radps2",
                "dddq_max_radps3", "cartesian_speed_max_mps", "cartesian_accel_max_mps2",
                "cartesian_jerk_max_mps3", "q_home_rad"]
        missing = [k for k in keys if k not in d]
        if missing:
            raise ValueError(f"{source}: missing keys {missing}")
        arr = {k: np.asarray(d[k], dtype=float) for k in keys[1:]}
        if arr["dh"].shape != (7, 3):
            raise ValueError(f"{source}: dh must be 7 rows of [a_m, d_m, alpha_rad], got shape {arr['dh'].shape}")
        for k in keys[3:8] + ["q_home_rad"]:
            if arr[k].shape != (7,):
                raise ValueError(f"{source}: {k} must have 7 values, got {arr[k].shape}")
        if np.any(arr["q_min_rad"] >= arr["q_max_rad"]):
            raise ValueError(f"{source}: every q_min_rad must be below q_max_rad")
        for k in ("dq_max_radps", "ddq_max_radps2", "dddq_max_radps3"):
            if np.any(arr[k] <= 0):
                raise ValueError(f"{source}: {k} must be positive")
        for a in arr.values():
            a.setflags(write=False)
        return cls(name=str(d["name"]), dh=arr["dh"], flange_d_m=float(arr["flange_d_m"]),
                   q_min_rad=arr["q_min_rad"], q_max_rad=arr["q_max_rad"], dq_max_radps=arr["dq_max_radps"],
                   ddq_max_radps2=arr["ddq_max_radps2"], dddq_max_radps3=arr["dddq_max_radps3"],
                   cartesian_speed_max_mps=float(arr["cartesian_speed_max_mps"]),
                   cartesian_accel_max_mps2=float(arr["cartesian_accel_max_mps2"]),
                   cartesian_jerk_max_mps3=float(arr["cartesian_jerk_max_mps3"]),
                   q_home_rad=arr["q_home_rad"])

    # -- kinematics ------------------------------------------------------------------------------
    def joint_frames(self, q) -> np.ndarray:
        """Frames ``T_base_i`` of joints 1..7 and the flange for ``q`` of shape ``(..., 7)``:
        returns ``(..., 8, 4, 4)``."""
        q = np.asarray(q, dtype=float)
        batch = q.shape[:-1]
        if q.shape[-1] != 7:
            raise ValueError(f"{self.name}: joint vectors need 7 values, got shape {q.shape}")
        out = np.empty(batch + (8, 4, 4))
        T = np.broadcast_to(np.eye(4), batch + (4, 4)).copy()
        for i in range(7):
            a, d, alpha = self.dh[i]
            ca, sa = np.cos(alpha), np.sin(alpha)
            c, s = np.cos(q[..., i]), np.sin(q[..., i])
            # RotX(alpha) TransX(a) RotZ(q) TransZ(d), multiplied out
            A = np.zeros(batch + (4, 4))
            A[..., 0, 0] = c
            A[..., 0, 1] = -s
            A[..., 0, 3] = a
            A[..., 1, 0] = s * ca
            A[..., 1, 1] = c * ca
            A[..., 1, 2] = -sa
            A[..., 1, 3] = -sa * d
            A[..., 2, 0] = s * sa
            A[..., 2, 1] = c * sa
            A[..., 2, 2] = ca
            A[..., 2, 3] = ca * d
            A[..., 3, 3] = 1.0
            T = T @ A
            out[..., i, :, :] = T
        F = np.eye(4)
        F[2, 3] = self.flange_d_m
        out[..., 7, :, :] = T @ F
        return out

    def fk_flange(self, q) -> np.ndarray:
        """``T_base_flange(q)``, shape ``(..., 4, 4)``."""
        return self.joint_frames(q)[..., 7, :, :]

    def within_limits(self, q, tol_rad: float = 0.0) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.q_min_rad - tol_rad) & (q <= self.q_max_rad + tol_rad), axis=-1)


def load_robot_model(name: str) -> RobotModel:
    """Load ``conf/robot_model/<name>.yaml``; unknown names are refused with the list of models."""
    import yaml

    names = available_robot_models()
    if not isinstance(name, str) or name not in names:
        raise ValueError(f"backend.robot_model={name!r} is not a known robot model; choose one of {names} "
                         f"(files in {_MODEL_DIR})")
    path = _MODEL_DIR / f"{name}.yaml"
    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f)
    return RobotModel.from_dict(data, source=str(path))


class ArmSetup:
    """A robot model placed in the cell: ``T_table_base`` (calibration) and ``T_flange_tool`` (spatula).

    All poses returned are tool poses in the table frame.
    """

    def __init__(self, model: RobotModel, T_table_base: np.ndarray, T_flange_tool: np.ndarray):
        self.model = model
        self.T_table_base = np.asarray(T_table_base, dtype=float)
        self.T_flange_tool = np.asarray(T_flange_tool, dtype=float)
        for nm, T in (("T_table_base", self.T_table_base), ("T_flange_tool", self.T_flange_tool)):
            if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
                raise ValueError(f"{nm} must be a rigid 4 x 4 transform")

    def tool_pose(self, q) -> np.ndarray:
        """``T_table_tool(q)``, shape ``(..., 4, 4)``."""
        return self.T_table_base @ self.model.fk_flange(q) @ self.T_flange_tool

    def tool_position(self, q) -> np.ndarray:
        """Tool-point positions in the table frame, ``(..., 3)`` metres."""
        return self.tool_pose(q)[..., :3, 3]

    def frames_in_table(self, q) -> np.ndarray:
        """Joint frames 1..7, flange and tool in the table frame, ``(..., 9, 4, 4)``."""
        fr = self.T_table_base @ self.model.joint_frames(q)
        tool = fr[..., 7:8, :, :] @ self.T_flange_tool
        return np.concatenate([fr, tool], axis=-3)

    def pose_and_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Tool pose (4 x 4) and the 6 x 7 geometric Jacobian ``[J_v; J_w]`` in the table frame."""
        fr = self.frames_in_table(np.asarray(q, dtype=float))
        p_tool = fr[8, :3, 3]
        z = fr[:7, :3, 2]
        p = fr[:7, :3, 3]
        J = np.empty((6, 7))
        J[:3] = np.cross(z, p_tool - p).T
        J[3:] = z.T
        return fr[8], J
