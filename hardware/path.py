"""From a planned :class:`~tabletop.heightmap.Sweep` to the tool poses of one sweep motion.

A sweep motion is five segments, each starting and ending at rest (table frame, metres):

1. ``transit``: joint-space line from the measured configuration to the approach pose
   ``(X_start, z_clear)`` above the start;
2. ``descent``: vertical line down to ``(X_start, z_sweep)``;
3. ``sweep``: the straight line ``X_start -> X_end`` at ``z_sweep`` and the configured speed;
4. ``lift``: vertical line up to ``(X_end, z_clear)``;
5. ``retreat``: horizontal line at ``z_clear`` to the park point, out of the depth camera's view of
   the material.

Tool orientation during the Cartesian segments: the blade is vertical (tool z axis pointing down,
``-z_table``) and perpendicular to the sweep (tool x axis, the blade normal, along the sweep direction
``n_fw`` up to sign). A flat blade pushes the same with either face, so the yaw is chosen as ``psi`` or
``psi + pi`` (``psi = atan2(n_y, n_x)``), whichever lies within ``pi/2`` of a fixed reference yaw: this
bounds the last joint's excursion over a whole episode (no drift from sweep to sweep).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hardware.errors import PlanningError
from tabletop.heightmap import Sweep

__all__ = ["SweepGeometry", "ToolSegment", "down_pose", "blade_yaw", "line_poses", "SEGMENTS"]

SEGMENTS = ("transit", "descent", "sweep", "lift", "retreat")


@dataclass(frozen=True)
class SweepGeometry:
    """Heights and spacing of a sweep motion.

    Args:
        sweep_height_m: height of the blade's lower edge above the table during the sweep.
        clearance_height_m: height of approach, lift and retreat (above the material).
        park_xy_m: where the tool waits between sweeps (table frame), out of the camera's view.
        sample_spacing_m: IK sample spacing along Cartesian segments.
        reference_yaw_rad: the blade yaw is kept within pi/2 of this (table frame).
    """

    sweep_height_m: float = 0.005
    clearance_height_m: float = 0.10
    park_xy_m: tuple[float, float] = (0.25, 0.05)
    sample_spacing_m: float = 0.005
    reference_yaw_rad: float = 0.0

    def __post_init__(self):
        if not 0 <= self.sweep_height_m < self.clearance_height_m:
            raise ValueError(f"backend.geometry: need 0 <= sweep_height_m ({self.sweep_height_m}) < "
                             f"clearance_height_m ({self.clearance_height_m})")
        if not 0 < self.sample_spacing_m <= 0.05:
            raise ValueError(f"backend.geometry.sample_spacing_m={self.sample_spacing_m} must be in (0, 0.05] m")


@dataclass
class ToolSegment:
    """One segment: dense tool poses ``(N, 4, 4)`` (Cartesian segments) and its speed limit (m/s)."""

    name: str
    poses: np.ndarray | None
    speed_max_mps: float


def down_pose(xyz_m, yaw_rad: float) -> np.ndarray:
    """Tool pose with the blade vertical (tool z = -z_table) and blade normal at ``yaw_rad``."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.eye(4)
    T[:3, :3] = [[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]]
    T[:3, 3] = xyz_m
    return T


def blade_yaw(sweep: Sweep, reference_yaw_rad: float) -> float:
    """Yaw of the blade normal for ``sweep``: the sweep direction or its opposite, within pi/2 of the
    reference."""
    d = sweep.direction
    psi = float(np.arctan2(d[1], d[0]))
    diff = (psi - reference_yaw_rad + np.pi) % (2 * np.pi) - np.pi
    if abs(diff) > np.pi / 2:
        psi += np.pi if diff < 0 else -np.pi
        diff = (psi - reference_yaw_rad + np.pi) % (2 * np.pi) - np.pi
    return float(reference_yaw_rad + diff)


def line_poses(p0, p1, yaw_rad: float, spacing_m: float) -> np.ndarray:
    """Poses along the straight line ``p0 -> p1`` every ``<= spacing_m`` (both ends included)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = max(2, int(np.ceil(np.linalg.norm(p1 - p0) / spacing_m)) + 1)
    u = np.linspace(0.0, 1.0, n)
    T = np.broadcast_to(down_pose(p0, yaw_rad), (n, 4, 4)).copy()
    T[:, :3, 3] = p0 + u[:, None] * (p1 - p0)
    return T


def cartesian_segments(sweep: Sweep, geom: SweepGeometry, yaw_rad: float, sweep_speed_mps: float,
                       move_speed_mps: float) -> list[ToolSegment]:
    """The four Cartesian segments (descent, sweep, lift, retreat) of ``sweep``: the blade's lower
    edge sweeps at ``geom.sweep_height_m + sweep.blade_height_m`` (a grading sweep is held higher)."""
    zs, zc = geom.sweep_height_m + sweep.blade_height_m, geom.clearance_height_m
    if not zs < zc:
        raise PlanningError(f"sweep blade_height_m={sweep.blade_height_m:g} m puts the blade at {zs:g} m, not below "
                         f"backend.geometry.clearance_height_m={zc:g} m")
    s0 = np.array([*sweep.start_m, zs])
    s1 = np.array([*sweep.end_m, zs])
    a0 = np.array([*sweep.start_m, zc])
    a1 = np.array([*sweep.end_m, zc])
    park = np.array([*geom.park_xy_m, zc])
    h = geom.sample_spacing_m
    return [
        ToolSegment("descent", line_poses(a0, s0, yaw_rad, h), move_speed_mps),
        ToolSegment("sweep", line_poses(s0, s1, yaw_rad, h), sweep_speed_mps),
        ToolSegment("lift", line_poses(s1, a1, yaw_rad, h), move_speed_mps),
        ToolSegment("retreat", line_poses(a1, park, yaw_rad, h), move_speed_mps),
    ]
