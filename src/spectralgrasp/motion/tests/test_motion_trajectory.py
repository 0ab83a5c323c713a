"""Waypoints -> LQT -> IK per sample -> JointTrajectory; the pick; JSON; time scaling with ruckig."""

import numpy as np
import pytest

from spectralgrasp.errors import FieldError, UnreachableError
from spectralgrasp.motion.arm import JOINT_LIMITS_RAD, JOINT_NAMES, dh_forward
from spectralgrasp.motion.timing import CartesianLimits, JointLimits, check_joints
from spectralgrasp.motion.trajectory import (
    TRAJECTORY_FIELDS,
    JointTrajectory,
    PickMotion,
    around_base,
    pick_waypoints,
    plan_pick,
    plan_trajectory,
)

START, PICK, RELEASE = [300.0, 0.0, 150.0], [350.0, 80.0, 10.0], [200.0, -300.0, 120.0]


@pytest.fixture(scope="module")
def pick():
    return plan_pick(START, PICK, RELEASE)


def test_pick_waypoints_go_down_and_up_vertically():
    plan = pick_waypoints(START, PICK, RELEASE, PickMotion(hover_gap_mm=3.0))
    W = dict(zip(plan.labels, plan.waypoints_mm))
    assert np.allclose(W["grip"], np.add(PICK, [0, 0, 3.0]))
    assert np.allclose(W["above"][:2], PICK[:2]) and np.allclose(W["lift"][:2], PICK[:2])
    assert np.allclose(W["transit"][:2], RELEASE[:2]) and np.allclose(W["release"], RELEASE)
    assert W["transit"][2] >= W["release"][2] and W["retreat"][2] > W["release"][2]
    assert dict((plan.labels[i], e) for i, e in plan.events) == {"grip": "cup_on", "release": "cup_off"}


def test_pick_trajectory_follows_its_tool_path_with_the_tool_down(pick):
    assert pick.joint_names == JOINT_NAMES
    assert pick.positions_rad.shape == (pick.time_from_start_s.size, 6) == pick.velocities_rad_s.shape
    assert np.allclose(np.diff(pick.time_from_start_s), 1 / pick.rate_hz)
    for k in range(0, pick.time_from_start_s.size, 7):
        T = dh_forward(pick.positions_rad[k], 100.0)  # independent forward kinematics
        assert np.linalg.norm(T[:3, 3] - pick.xyz_mm[k]) < 0.05
        assert T[2, 2] < -0.9999
    q = pick.positions_rad
    assert np.all(q >= JOINT_LIMITS_RAD[:, 0]) and np.all(q <= JOINT_LIMITS_RAD[:, 1])
    assert pick.cartesian_report.ok and pick.joint_report.ok


def test_pick_passes_its_waypoints_and_fires_the_cup_at_the_grip_and_release(pick):
    plan = pick_waypoints(START, PICK, RELEASE)
    idx = np.rint(pick.waypoint_times_s * pick.rate_hz).astype(int)
    assert np.linalg.norm(pick.xyz_mm[idx] - plan.waypoints_mm, axis=1).max() < 0.05
    on, off = pick.events
    assert (on.name, off.name) == ("cup_on", "cup_off") and on.time_s < off.time_s
    k_on = round(on.time_s * pick.rate_hz)
    assert np.linalg.norm(pick.xyz_mm[k_on] - plan.waypoints_mm[plan.labels.index("grip")]) < 0.05
    # The cup holds still over the piece for the grip dwell, then leaves straight up.
    hold = pick.xyz_mm[k_on : k_on + round(0.3 * pick.rate_hz)]
    assert np.ptp(hold, axis=0).max() < 0.05
    lift = pick.xyz_mm[k_on : round(pick.waypoint_times_s[plan.labels.index("lift")] * pick.rate_hz)]
    assert np.abs(lift[:, :2] - PICK[:2]).max() < 0.1


def test_json_has_exactly_the_issue_fields_and_round_trips(pick):
    d = pick.to_dict()
    assert tuple(d) == TRAJECTORY_FIELDS
    back = JointTrajectory.from_dict(d)
    assert np.allclose(back.positions_rad, pick.positions_rad, atol=1e-7)
    assert np.allclose(back.xyz_mm, pick.xyz_mm, atol=1e-3)
    bad = dict(d, positions_rad=d["positions_rad"][:-1])
    with pytest.raises(FieldError, match="positions_rad"):
        JointTrajectory.from_dict(bad)


def test_unreachable_waypoint_is_named():
    with pytest.raises(UnreachableError, match=r"waypoint 2 \[900.0, 0.0, 50.0\] mm is unreachable") as e:
        plan_trajectory([[300, 0, 150], [350, 0, 100], [900, 0, 50]])
    assert e.value.index == 2
    with pytest.raises(UnreachableError, match="transit"):  # the first waypoint behind the base
        plan_pick(START, PICK, [-320.0, 0.0, 60.0])  # behind the base, J1 cannot turn there


def test_a_path_through_the_base_column_is_named():
    # Both ends reachable, the straight line between them passes over the base.
    with pytest.raises(UnreachableError, match=r"the path from waypoint 0 to waypoint 1 at t = .* from the J1 axis"):
        plan_trajectory([[200.0, 100.0, 150.0], [-200.0, -100.0, 150.0]])


def test_joint_limit_violation_is_retimed_with_ruckig():
    # A J1 speed limit far below the catalogue's: the transit segment breaks it and must be slowed.
    slow = JointLimits(velocity_rad_s=(0.8, 8, 9, 9, 9, 15))
    free = plan_pick(START, PICK, RELEASE)
    assert not check_joints(free.positions_rad, 0.01, slow).ok
    tight = plan_pick(START, PICK, RELEASE, joint_limits=slow)
    assert tight.retimed_segments and tight.joint_report.ok
    assert tight.duration_s > free.duration_s
    assert tight.cartesian_report.ok
    assert np.linalg.norm(tight.xyz_mm[-1] - free.xyz_mm[-1]) < 0.05  # same end point


def test_cartesian_limits_shape_the_duration():
    fast = plan_trajectory([[300, 0, 150], [300, 200, 150]], cartesian_limits=CartesianLimits(1000, 5000, 1e5))
    slow = plan_trajectory([[300, 0, 150], [300, 200, 150]], cartesian_limits=CartesianLimits(250, 1000, 1e4))
    assert slow.duration_s > 2 * fast.duration_s
    assert slow.cartesian_report.peak["velocity"] <= 250.0


def test_a_move_across_the_base_goes_round_it_without_stopping():
    # From the +y side of the base to a bin on the -y side, behind the J1 axis's x.
    start, pick, release = [150.0, 250.0, 150.0], [200.0, 180.0, 5.0], [-120.0, -280.0, 120.0]
    plan = pick_waypoints(start, pick, release, PickMotion(base_clearance_mm=140.0))
    vias = [i for i, name in enumerate(plan.labels) if name.startswith("via")]
    assert vias and not plan.stops[vias].any()
    route = plan.waypoints_mm
    traj = plan_pick(start, pick, release)
    r = np.hypot(traj.xyz_mm[:, 0], traj.xyz_mm[:, 1])
    assert r.min() > 130.0  # the straight transit would pass 40 mm from the axis
    speed = np.linalg.norm(np.gradient(traj.xyz_mm, 0.01, axis=0), axis=1)
    at_via = np.rint(traj.waypoint_times_s[vias] * traj.rate_hz).astype(int)
    assert speed[at_via].min() > 100.0  # passed through, not stopped at
    assert traj.cartesian_report.ok and traj.joint_report.ok
    assert np.linalg.norm(traj.xyz_mm[np.rint(traj.waypoint_times_s * 100).astype(int)] - route, axis=1).max() < 0.05


def test_around_base_leaves_clear_moves_alone_and_keeps_off_the_back():
    assert around_base([300.0, 100.0, 150.0], [300.0, -100.0, 150.0], 140.0) == []
    vias = around_base([100.0, 200.0, 150.0], [100.0, -200.0, 120.0], 140.0)
    assert vias and all(v[0] > 0 for v in vias)  # round the front (azimuth 0), not behind the base
    assert all(120.0 <= v[2] <= 150.0 for v in vias)


@pytest.mark.slow
def test_picks_over_a_table_to_bins_on_both_sides_all_plan():
    # The layout of the cell helper's default (table frame -> base: x + 280): every pick to every bin.
    bins = [(190.0, -350.0), (190.0, 360.0), (-120.0, -280.0), (-120.0, 290.0)]
    start = np.array([30.0, -300.0, 150.0])
    for px in (165.0, 280.0, 395.0):
        for py in (-205.0, 0.0, 215.0):
            for bx, by in bins:
                traj = plan_pick(start, [px, py, 2.0], [bx, by, 120.0])
                assert traj.cartesian_report.ok and traj.joint_report.ok
                start = traj.xyz_mm[-1]


def test_a_segment_can_have_its_own_slower_limits():
    W = [[300.0, 0.0, 150.0], [300.0, 0.0, 40.0], [300.0, 0.0, 5.0], [300.0, 0.0, 150.0]]
    slow = CartesianLimits(velocity_mm_s=20.0, acceleration_mm_s2=200.0, jerk_mm_s3=5000.0)
    traj = plan_trajectory(W, segment_limits=[None, slow, None])
    k0, k1 = np.rint(traj.waypoint_times_s[1:3] * traj.rate_hz).astype(int)
    speed = np.linalg.norm(np.gradient(traj.xyz_mm, 0.01, axis=0), axis=1)
    assert speed[k0 : k1 + 1].max() <= 20.0 * 1.01  # the gentle final descent
    assert speed[:k0].max() > 200.0  # the approach above it is fast
    assert traj.waypoint_times_s[2] - traj.waypoint_times_s[1] > 35.0 / 20.0


def test_the_arm_model_tracks_a_planned_pick_in_mujoco(pick):
    import mujoco

    from spectralgrasp.motion.arm import arm_model, position_command

    model = arm_model()
    data = mujoco.MjData(model)
    data.qpos[:] = pick.positions_rad[0]
    mujoco.mj_forward(model, data)
    sub = round(1 / (pick.rate_hz * model.opt.timestep))
    err = []
    for q, qd, p in zip(pick.positions_rad, pick.velocities_rad_s, pick.xyz_mm):
        data.ctrl[:] = position_command(model, q, qd)
        for _ in range(sub):
            mujoco.mj_step(model, data)
        err.append(np.linalg.norm(data.site("tool").xpos * 1000.0 - p))
    err = np.array(err)
    assert np.all(np.isfinite(err)) and err.max() < 8.0  # the servo lags a little while moving fast
    k_on = round(pick.events[0].time_s * pick.rate_hz)
    assert err[k_on + 10] < 0.5  # and has settled over the piece 0.1 s into the grip hold
