"""Sweep -> validated 1 kHz joint trajectory: geometry (:mod:`hardware.path`), IK
(:mod:`hardware.ik`), timing (:mod:`hardware.timing`) and checks (:mod:`hardware.validate`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from hardware.errors import PlanningError
from hardware.ik import solve_ik, track_path
from hardware.kinematics import ArmSetup
from hardware.path import SweepGeometry, blade_yaw, cartesian_segments, down_pose
from hardware.timing import TimingLimits, Trajectory, concatenate, parameterize_segment
from hardware.validate import Envelope, SweepSpec, validate_trajectory
from tabletop.heightmap import Grid, Sweep

__all__ = ["SweepMotionPlanner", "PlannedSweep"]


def _transit_poses(T_from: np.ndarray, T_to: np.ndarray, geom: SweepGeometry) -> np.ndarray:
    """Vertical tool poses from ``T_from`` up to clearance height, then along the straight line at
    clearance height to ``T_to`` with the yaw turning linearly (the shorter way round)."""
    h = geom.sample_spacing_m
    yaw0 = float(np.arctan2(T_from[1, 0], T_from[0, 0]))
    yaw1 = float(np.arctan2(T_to[1, 0], T_to[0, 0]))
    dyaw = (yaw1 - yaw0 + np.pi) % (2 * np.pi) - np.pi
    p0 = T_from[:3, 3]
    p_up = np.array([p0[0], p0[1], max(p0[2], geom.clearance_height_m)])
    p1 = T_to[:3, 3]
    n_up = max(2, int(np.ceil(abs(p_up[2] - p0[2]) / h)) + 1)
    n_across = max(2, int(np.ceil(max(np.linalg.norm(p1 - p_up) / h, abs(dyaw) / 0.02))) + 1)
    up = [down_pose(p0 + u * (p_up - p0), yaw0) for u in np.linspace(0, 1, n_up)]
    across = [down_pose(p_up + u * (p1 - p_up), yaw0 + u * dyaw) for u in np.linspace(0, 1, n_across)[1:]]
    return np.array(up + across)


@dataclass
class PlannedSweep:
    trajectory: Trajectory
    spec: SweepSpec
    report: dict = field(default_factory=dict)
    plan_s: float = 0.0


class SweepMotionPlanner:
    """Plans and validates the motion of one sweep for an arm in the cell.

    Args:
        setup: robot model, base calibration and tool.
        grid: the workspace; sweeps must lie in it (up to ``sweep_margin_m``).
        geometry: heights, park point and sampling (:class:`~hardware.path.SweepGeometry`).
        sweep_speed_mps: tool speed limit along the sweep; ``move_speed_mps`` elsewhere.
        velocity_scale: fraction of the joint velocity limits given to toppra.
        acceleration_scale: fraction of the joint acceleration limits given to toppra.
        cartesian_accel_mps2: tool acceleration limit given to toppra.
        validation_margin: trajectories are validated against ``margin x`` the model's limits.
        envelope_margin_m: the tool may leave the workspace rectangle by this much (to the park point).
        envelope_z_max_m: highest tool height allowed (below the camera), metres.
        min_sweep_length_m: shorter sweeps are refused.
        transit_dip_m: a joint-space transit that starts with the blade hanging above the material
            may dip at most this far below the lower of its two ends (metres).

    IK seeds (:meth:`seeds`): from the park pose, the first attempt is the Cartesian transit that
    continues the current branch; if any later segment fails on that branch, each further seed
    gives an approach configuration reached by a joint-space transit, checked not to dip towards
    the material, and the whole chain is tracked again from there.
    """

    def __init__(self, setup: ArmSetup, grid: Grid, geometry: SweepGeometry | None = None, *,
                 sweep_speed_mps: float = 0.1, move_speed_mps: float = 0.25, velocity_scale: float = 0.5,
                 acceleration_scale: float = 0.3, cartesian_accel_mps2: float = 1.0,
                 validation_margin: float = 1.0, envelope_margin_m: float = 0.25, envelope_z_max_m: float = 0.6,
                 sweep_margin_m: float = 1e-6,
                 min_sweep_length_m: float = 0.005, transit_dip_m: float = 0.02, filter_s=(0.02, 0.01), gridpoints: int = 60):
        self.setup = setup
        self.grid = grid
        self.geometry = geometry or SweepGeometry()
        m = setup.model
        for nm, v, hi in (("sweep_speed_mps", sweep_speed_mps, m.cartesian_speed_max_mps),
                          ("move_speed_mps", move_speed_mps, m.cartesian_speed_max_mps),
                          ("cartesian_accel_mps2", cartesian_accel_mps2, m.cartesian_accel_max_mps2)):
            if not 0 < v <= hi:
                raise ValueError(f"backend.motion.{nm}={v} must be in (0, {hi}] for robot model {m.name}")
        for nm, v in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale),
                      ("validation_margin", validation_margin)):
            if not 0 < v <= 1:
                raise ValueError(f"backend.motion.{nm}={v} must be in (0, 1]")
        self.sweep_speed_mps = float(sweep_speed_mps)
        self.move_speed_mps = float(move_speed_mps)
        self.limits = TimingLimits(m.dq_max_radps * velocity_scale, m.ddq_max_radps2 * acceleration_scale,
                                   float(cartesian_accel_mps2), tuple(filter_s), int(gridpoints))
        self.validation_margin = float(validation_margin)
        self.sweep_margin_m = float(sweep_margin_m)
        self.min_sweep_length_m = float(min_sweep_length_m)
        self.transit_dip_m = float(transit_dip_m)
        # toppra limits the tool's arc length c(s) of the spline through the IK samples; forward
        # kinematics between the samples can run a few per cent faster, so toppra gets 97 % of each
        # Cartesian speed limit and validation checks the full limit
        self.speed_headroom = 0.97
        rng = np.random.default_rng(12345)
        lo, hi = m.q_min_rad, m.q_max_rad
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        self._extra_seeds = [mid + 0.6 * half * rng.uniform(-1, 1, 7) for _ in range(8)]
        x0, x1, y0, y1 = grid.extent_m
        e = float(envelope_margin_m)
        g = self.geometry
        self.envelope = Envelope((x0 - e, x1 + e), (y0 - e, y1 + e),
                                 (g.sweep_height_m - 1e-3, float(envelope_z_max_m)))
        px, py = g.park_xy_m
        if not (x0 - e <= px <= x1 + e and y0 - e <= py <= y1 + e):
            raise ValueError(f"backend.geometry.park_xy_m={list(g.park_xy_m)} lies outside the workspace "
                             f"envelope x in [{x0 - e}, {x1 + e}], y in [{y0 - e}, {y1 + e}] m")

    def check_sweep(self, sweep: Sweep) -> None:
        """Refuse sweeps outside the workspace or too short, before any IK."""
        for nm, p in (("start", sweep.start_m), ("end", sweep.end_m)):
            if not self.grid.contains(p[None], margin_m=-self.sweep_margin_m)[0]:
                x0, x1, y0, y1 = self.grid.extent_m
                raise PlanningError(f"sweep {nm} ({p[0]:.3f}, {p[1]:.3f}) m lies outside the reachable workspace "
                                    f"x in [{x0}, {x1}], y in [{y0}, {y1}] m; refused before any motion")
        if sweep.length_m < self.min_sweep_length_m:
            raise PlanningError(f"sweep of {1000 * sweep.length_m:.1f} mm is shorter than "
                                f"{1000 * self.min_sweep_length_m:.1f} mm; refused")

    def plan(self, sweep: Sweep, q_measured) -> PlannedSweep:
        """Plan the five segments from ``q_measured``, time them and validate the result.

        Raises :class:`~hardware.errors.PlanningError` (or its subclasses) before any motion.
        """
        t0 = time.perf_counter()
        self.check_sweep(sweep)
        setup, g = self.setup, self.geometry
        q_meas = np.asarray(q_measured, dtype=float)
        if q_meas.shape != (7,) or not np.all(np.isfinite(q_meas)):
            raise PlanningError(f"measured configuration must be 7 finite joint angles, got {q_measured!r}")
        yaw = blade_yaw(sweep, g.reference_yaw_rad)
        segs = cartesian_segments(sweep, g, yaw, self.sweep_speed_mps, self.move_speed_mps)
        last_error: PlanningError | None = None
        for seed in self.seeds(q_meas):
            try:
                parts = self._segments(segs, q_meas, seed)
                break
            except PlanningError as exc:  # this seed's branch fails somewhere: try the next seed
                last_error = exc
        else:
            raise last_error
        traj = concatenate(parts, setup.model.name)
        spec = SweepSpec(sweep.start_m.copy(), sweep.end_m.copy(), g.sweep_height_m + sweep.blade_height_m, yaw,
                         self.sweep_speed_mps)
        report = validate_trajectory(traj, setup, q_meas, sweep=spec, envelope=self.envelope,
                                     margin=self.validation_margin)
        report["duration_s"] = traj.duration_s
        return PlannedSweep(traj, spec, report, time.perf_counter() - t0)

    def seeds(self, q_meas: np.ndarray):
        """IK seeds for the approach pose: the measured configuration, the home posture, then a fixed
        set of spread-out configurations (deterministic, so planning is repeatable)."""
        yield q_meas
        yield self.setup.model.q_home_rad
        yield from self._extra_seeds

    def _segments(self, segs, q_meas: np.ndarray, seed: np.ndarray) -> list[Trajectory]:
        setup = self.setup
        q_start = q_meas
        T_c = setup.tool_pose(q_meas)
        vertical = np.arccos(np.clip(-T_c[2, 2], -1, 1)) < np.radians(2.0)
        if vertical and seed is q_meas:
            # the blade already hangs vertically (the park pose after a sweep): a Cartesian transit at
            # clearance height, so the tool never dips towards the table between configurations
            poses = _transit_poses(T_c, segs[0].poses[0], self.geometry)
            q_tr = track_path(setup, poses, q_meas)
            q_tr[0] = q_meas
            p_tr = poses[:, :3, 3]
            q_app = q_tr[-1]
        else:
            # any other posture (e.g. the first sweep from wherever the arm stands), or another IK
            # branch for this sweep: a joint-space line to the approach configuration, pulled towards
            # the home posture
            q_app = solve_ik(setup, segs[0].poses[0], seed, q_rest=setup.model.q_home_rad)
            n_transit = max(3, int(np.ceil(np.abs(q_app - q_start).max() / 0.02)) + 1)
            u = np.linspace(0.0, 1.0, n_transit)[:, None]
            q_tr = q_start + u * (q_app - q_start)
            p_tr = setup.tool_position(q_tr)
            if vertical:
                # from above the material: the joint-space line must not dip towards it
                z_min = min(T_c[2, 3], segs[0].poses[0][2, 3]) - self.transit_dip_m
                k = int(np.argmin(p_tr[:, 2]))
                if p_tr[k, 2] < z_min:
                    raise PlanningError(f"joint-space transit dips to z = {p_tr[k, 2]:.3f} m, below {z_min:.3f} m")
        parts = []
        tr = parameterize_segment(q_tr, p_tr, self.speed_headroom * self.move_speed_mps, self.limits,
                                  setup.model.name, "transit")
        if tr is not None:
            parts.append(tr)
        q = q_app
        for seg in segs:
            qs = track_path(setup, seg.poses, q)
            # the segment starts exactly where the previous one ended (rest to rest), even where that
            # solution was accepted a fraction of a millimetre short and the re-solve would move it
            qs[0] = q
            part = parameterize_segment(qs, seg.poses[:, :3, 3], self.speed_headroom * seg.speed_max_mps,
                                        self.limits, setup.model.name, seg.name)
            if part is not None:
                parts.append(part)
            q = qs[-1]
        return parts

    def validate(self, planned: PlannedSweep, q_measured) -> dict:
        """Re-validate a planned sweep against a (fresh) measured configuration."""
        return validate_trajectory(planned.trajectory, self.setup, q_measured, sweep=planned.spec,
                                   envelope=self.envelope, margin=self.validation_margin)

    def home_pose(self) -> np.ndarray:
        """The park pose (tool above the park point, blade at the reference yaw)."""
        g = self.geometry
        return down_pose([*g.park_xy_m, g.clearance_height_m], g.reference_yaw_rad)
