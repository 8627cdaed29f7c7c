"""Franka kinematics, IK, toppra timing and trajectory validation (hardware/)."""

import itertools

import numpy as np
import pytest

from hardware.errors import PlanningError, UnreachableError, ValidationError
from hardware.ik import solve_ik
from hardware.kinematics import ArmSetup, load_robot_model, pose_matrix
from hardware.path import SweepGeometry, down_pose
from hardware.planning import SweepMotionPlanner
from hardware.timing import DT_S
from hardware.validate import SweepSpec, validate_trajectory
from planners.heightmap import Grid, Sweep

MODELS = ["fer", "fr3"]


def _setup(name, base=(0.25, -0.16, -0.25)):
    m = load_robot_model(name)
    return ArmSetup(m, pose_matrix(base, (0, 0, np.pi / 2)), pose_matrix((0, 0, 0.2), (0, 0, 0)))


def _planner(name, **kw):
    setup = _setup(name, **kw)
    T = setup.tool_pose(setup.model.q_home_rad)
    geom = SweepGeometry(reference_yaw_rad=float(np.arctan2(T[1, 0], T[0, 0])))
    return SweepMotionPlanner(setup, Grid.for_workspace(), geom)


def _park_q(planner):
    return solve_ik(planner.setup, planner.home_pose(), planner.setup.model.q_home_rad)


@pytest.fixture(scope="module", params=MODELS)
def planner(request):
    return _planner(request.param)


@pytest.fixture(scope="module")
def planned(planner):
    q0 = _park_q(planner)
    return planner.plan(Sweep([0.1, 0.15], [0.4, 0.35]), q0), q0


def test_fk_matches_panda_py_independent_implementation():
    panda_py = pytest.importorskip("panda_py")
    m = load_robot_model("fer")
    # panda_py reports the Franka Hand's frame: flange . TransZ(0.1034) . RotZ(-pi/4)
    T_hand = pose_matrix((0, 0, 0.1034), (0, 0, -np.pi / 4))
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(m.q_min_rad, m.q_max_rad)
        assert np.abs(m.fk_flange(q) @ T_hand - panda_py.fk(q)).max() < 1e-3


@pytest.mark.parametrize("name", MODELS)
def test_jacobian_matches_finite_differences(name):
    setup = _setup(name)
    q = setup.model.q_home_rad + 0.1
    T, J = setup.pose_and_jacobian(q)
    eps = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        T2 = setup.tool_pose(q + dq)
        assert np.allclose((T2[:3, 3] - T[:3, 3]) / eps, J[:3, i], atol=1e-5)
        dR = (T2[:3, :3] - T[:3, :3]) / eps @ T[:3, :3].T  # skew(omega)
        assert np.allclose([dR[2, 1], dR[0, 2], dR[1, 0]], J[3:, i], atol=1e-5)


def test_unknown_robot_model_is_refused():
    with pytest.raises(ValueError, match="robot_model='ur5'.*fer.*fr3"):
        load_robot_model("ur5")


def test_random_sweeps_pass_validation_for_both_models(planner):
    """Random sweeps across the whole workspace, chained from each other's end configuration."""
    rng = np.random.default_rng(7)
    q = _park_q(planner)
    for _ in range(8):
        s, e = rng.uniform(0.0, 0.5, 2), rng.uniform(0.0, 0.5, 2)
        if np.linalg.norm(e - s) < 0.02:
            continue
        p = planner.plan(Sweep(s, e), q)
        r = p.report
        assert r["max_velocity_ratio"] <= 1 and r["max_acceleration_ratio"] <= 1 and r["max_jerk_ratio"] <= 1
        assert r["max_line_deviation_m"] <= 1e-3
        assert r["max_sweep_speed_mps"] <= planner.sweep_speed_mps * 1.01
        traj = p.trajectory
        assert np.allclose(np.diff(traj.t), DT_S)
        assert np.array_equal(traj.q[0], q)
        assert np.abs(traj.dq[[0, -1]]).max() == 0 and np.abs(traj.ddq[[0, -1]]).max() == 0
        q = traj.q[-1]


def test_sweeps_between_corners_and_edge_midpoints_pass_validation(planner):
    """Every pair of the workspace's four corners and four edge midpoints, both directions in turn,
    chained from each other's end configuration: the far corners at clearance height and the near
    edge right in front of the base are the hardest poses of the layout."""
    x0, x1, y0, y1 = planner.grid.extent_m
    xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
    points = [(x0, y0), (xm, y0), (x1, y0), (x1, ym), (x1, y1), (xm, y1), (x0, y1), (x0, ym)]
    q = _park_q(planner)
    done = 0
    for k, (i, j) in enumerate(itertools.combinations(range(len(points)), 2)):
        a, b = (points[i], points[j]) if k % 2 == 0 else (points[j], points[i])
        p = planner.plan(Sweep(a, b), q)  # raises PlanningError (unreachable, limit broken) otherwise
        r = p.report
        assert max(r["max_velocity_ratio"], r["max_acceleration_ratio"], r["max_jerk_ratio"]) <= 1
        assert r["max_line_deviation_m"] <= 1e-3
        assert np.array_equal(p.trajectory.q[0], q)
        # the lift and retreat really reached the clearance height above the sweep's end
        lift_end = p.trajectory.segments["lift"][1]
        tool = planner.setup.tool_position(p.trajectory.q[lift_end])
        assert np.allclose(tool, [*b, planner.geometry.clearance_height_m], atol=1e-3)
        q = p.trajectory.q[-1]
        done += 1
    assert done == 28


def test_sweep_segment_follows_the_line_at_speed(planned, planner):
    p, _ = planned
    a, b = p.trajectory.segments["sweep"]
    pos = planner.setup.tool_position(p.trajectory.q[a:b + 1])
    assert np.allclose(pos[0, :2], [0.1, 0.15], atol=1e-3) and np.allclose(pos[-1, :2], [0.4, 0.35], atol=1e-3)
    assert np.allclose(pos[:, 2], planner.geometry.sweep_height_m, atol=1e-3)
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / DT_S
    # the speed limit is reached on a long sweep (toppra is time-optimal under it)
    assert speed.max() > 0.95 * planner.sweep_speed_mps


def test_too_fast_segment_is_caught(planned, planner):
    p, q0 = planned
    t = p.trajectory
    a, b = t.segments["sweep"]
    fast = type(t)(t.t.copy(), t.q.copy(), t.dq.copy(), t.ddq.copy(), t.robot_model, dict(t.segments))
    # play the middle of the sweep 40x faster: the same path, far less time
    k = np.arange(a, b, 40)
    n = len(k)
    fast.q = np.concatenate([t.q[:a], t.q[k], t.q[b:]])
    fast.dq = np.concatenate([t.dq[:a], 40 * t.dq[k], t.dq[b:]])
    fast.ddq = np.concatenate([t.ddq[:a], 1600 * t.ddq[k], t.ddq[b:]])
    fast.t = np.arange(len(fast.q)) * DT_S
    fast.segments = {"sweep": [a, a + n]}
    with pytest.raises(ValidationError) as err:
        validate_trajectory(fast, planner.setup, q0)
    e = err.value
    assert e.limit.split()[0] in ("velocity", "acceleration", "jerk") and e.joint in range(1, 8)
    assert a * DT_S <= e.time_s <= (a + n + 2) * DT_S
    assert "joint" in str(e) and "t =" in str(e)


def test_path_off_the_line_is_caught(planned, planner):
    p, q0 = planned
    spec = p.spec
    off = SweepSpec(spec.start_m + [0.0, 0.002], spec.end_m + [0.0, 0.002], spec.height_m, spec.yaw_rad,
                    spec.speed_max_mps)
    with pytest.raises(ValidationError, match="line deviation") as err:
        validate_trajectory(p.trajectory, planner.setup, q0, sweep=off, envelope=planner.envelope)
    a, b = p.trajectory.segments["sweep"]
    assert a * DT_S <= err.value.time_s <= b * DT_S and err.value.joint is None


def test_start_far_from_measured_q_is_caught(planned, planner):
    p, q0 = planned
    q_meas = q0.copy()
    q_meas[3] += 0.05
    with pytest.raises(ValidationError, match="start at the measured configuration") as err:
        planner.validate(p, q_meas)
    assert err.value.joint == 4 and err.value.time_s == 0.0


def test_joint_limit_violation_names_the_joint(planned, planner):
    p, q0 = planned
    t = p.trajectory
    bad = type(t)(t.t, t.q.copy(), t.dq, t.ddq, t.robot_model, t.segments)
    bad.q[500:, 6] = planner.setup.model.q_max_rad[6] + 0.01
    with pytest.raises(ValidationError, match="position") as err:
        validate_trajectory(bad, planner.setup, q0)
    assert err.value.joint == 7 and abs(err.value.time_s - 0.5) < 1e-9


def test_sweep_outside_workspace_is_refused(planner):
    q = _park_q(planner)
    with pytest.raises(PlanningError, match="outside the reachable workspace"):
        planner.plan(Sweep([0.1, 0.1], [0.7, 0.1]), q)


def test_unreachable_pose_is_refused():
    planner = _planner("fr3", base=(0.25, -0.9, -0.15))  # base far behind the table
    with pytest.raises(UnreachableError, match="unreachable tool pose"):
        planner.plan(Sweep([0.1, 0.45], [0.4, 0.45]), planner.setup.model.q_home_rad)
    setup = _setup("fer")
    with pytest.raises(UnreachableError, match=r"\(2\.000, 0\.000, 0\.100\)"):
        solve_ik(setup, down_pose([2.0, 0.0, 0.1], 0.0), setup.model.q_home_rad)


def test_ik_stays_on_one_branch_along_the_sweep(planned):
    p, _ = planned
    step = np.abs(np.diff(p.trajectory.q, axis=0)).max()
    assert step < 0.005  # rad per ms: no jump between samples
