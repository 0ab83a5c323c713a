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
    assert np.linalg.norm(pick.xyz_mm[k_on] - plan.waypoints_mm[2]) < 0.05
    # The cup holds still over the piece for the grip dwell, then leaves straight up.
    hold = pick.xyz_mm[k_on:k_on + round(0.3 * pick.rate_hz)]
    assert np.ptp(hold, axis=0).max() < 0.05
    lift = pick.xyz_mm[k_on:round(pick.waypoint_times_s[3] * pick.rate_hz)]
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
