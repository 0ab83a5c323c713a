"""TcpRobot (SGARM/1) against the loopback fake arm controller, one test per injected fault."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from spectralgrasp.devices.fake_robot_controller import FakeArmConfig, FakeRobotController, forward_kinematics_mm
from spectralgrasp.devices.robot import Robot, RobotAction
from spectralgrasp.devices.robot_tcp import TcpRobot
from spectralgrasp.errors import DeviceError, DeviceTimeout, FieldError

HOME = np.array(FakeArmConfig().q_start_rad)
GOAL = HOME + np.array([0.3, -0.2, 0.25, 0.1, -0.1, 0.4])
NARROW = FakeArmConfig(
    q_min_rad=(-1.0,) * 6, q_max_rad=(1.0, 0.0, 2.0, 0.0, 0.0, 1.0), q_start_rad=(0.0, -0.5, 0.5, -0.5, -0.5, 0.0)
)


@pytest.fixture
def arm():
    with FakeRobotController(lifetime_s=60.0) as ctl, TcpRobot("127.0.0.1", ctl.port) as robot:
        yield ctl, robot


def test_connects_streams_state_and_reaches_a_goal(arm):
    ctl, robot = arm
    assert isinstance(robot, Robot)
    assert (robot.model, robot.firmware, robot.stream_rate_hz) == ("FAKE-ARM-6", "1.0", 100.0)
    np.testing.assert_allclose(robot.v_max_rad_s, FakeArmConfig().v_max_rad_s)
    obs = robot.get_observation()
    np.testing.assert_allclose(obs.joint_positions_rad, HOME, atol=1e-6)
    np.testing.assert_allclose(obs.tool_xyz_mm, forward_kinematics_mm(HOME), atol=1e-3)
    obs = robot.move_to(GOAL, speed_fraction=0.5, timeout_s=5.0)
    assert np.all(np.abs(obs.joint_positions_rad - GOAL) <= robot.goal_tol_rad)
    np.testing.assert_allclose(obs.tool_xyz_mm, forward_kinematics_mm(obs.joint_positions_rad), atol=1e-3)
    assert not obs.in_fault and ctl.setpoints_received > 10


def test_state_arrives_at_the_stream_rate(arm):
    _, robot = arm
    stamps = set()
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        stamps.add(robot.get_observation().timestamp_s)
        time.sleep(0.002)
    assert 35 <= len(stamps) <= 55  # 100 Hz for 0.5 s


def test_a_set_point_outside_the_joint_limits_faults_and_the_arm_holds():
    with FakeRobotController(config=NARROW, lifetime_s=60.0) as ctl, TcpRobot("127.0.0.1", ctl.port) as robot:
        q = robot.get_observation().joint_positions_rad
        with pytest.raises(DeviceError, match="controller stopped the arm: LIMIT J2 .*outside"):
            robot.move_to(q + np.array([0, 1.0, 0, 0, 0, 0]), timeout_s=5.0)  # J2 limit is 0, it starts at -0.5
        held = robot.get_observation()
        assert held.in_fault and held.fault_reason == "LIMIT"
        assert held.joint_positions_rad[1] <= NARROW.q_max_rad[1] + 1e-9
        robot.send_action(RobotAction(q))  # ignored while in fault
        robot.reset()
        obs = robot.move_to(q + np.array([0.2, -0.1, 0, 0, 0, 0]), timeout_s=5.0)
        assert not obs.in_fault


def test_a_set_point_jump_faster_than_the_speed_limit_faults(arm):
    _, robot = arm
    q = robot.get_observation().joint_positions_rad
    robot.send_action(RobotAction(q + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])))  # 1 rad in 10 ms
    time.sleep(0.05)
    obs = robot.get_observation()
    assert obs.in_fault and obs.fault_reason == "SPEED"
    assert "SPEED J6" in robot.fault_reason()
    np.testing.assert_allclose(obs.joint_positions_rad, q, atol=1e-3)  # it did not jump


def test_software_estop_stops_a_motion_and_needs_a_reset(arm):
    ctl, robot = arm
    threading.Timer(0.15, robot.estop).start()
    with pytest.raises(DeviceError, match="ESTOP"):
        robot.move_to(GOAL, speed_fraction=0.2, timeout_s=5.0)
    stopped = robot.get_observation().joint_positions_rad
    for _ in range(10):
        robot.send_action(RobotAction(GOAL))
        time.sleep(0.01)
    np.testing.assert_allclose(robot.get_observation().joint_positions_rad, stopped, atol=1e-3)
    robot.reset()
    assert robot.move_to(GOAL, timeout_s=5.0).in_fault is False


def test_a_blocked_joint_does_not_reach_the_goal():
    with FakeRobotController(lifetime_s=60.0) as ctl, TcpRobot("127.0.0.1", ctl.port) as robot:
        ctl.set_faults(stall_joint=2)
        with pytest.raises(DeviceTimeout, match="goal not reached within 1.0 s: J3 is 0.25"):
            robot.move_to(GOAL, speed_fraction=1.0, timeout_s=1.0)


def test_a_controller_that_stops_answering_times_out(arm):
    ctl, robot = arm
    ctl.set_faults(mute=True)
    time.sleep(0.15)
    with pytest.raises(DeviceTimeout, match="no state from the controller for"):
        robot.get_observation()
    with pytest.raises(DeviceTimeout, match="no reply to FAULT within 0.5 s"):
        robot.fault_reason()
    with pytest.raises(DeviceError, match="out of sync.*connect"):
        robot.get_observation()


def test_a_dropped_connection_is_an_error_then_reconnects_and_the_arm_held(arm):
    ctl, robot = arm
    threading.Timer(0.1, ctl.drop_connections).start()
    with pytest.raises(DeviceError, match="closed by the controller"):
        robot.move_to(GOAL, speed_fraction=0.2, timeout_s=5.0)
    time.sleep(0.1)
    held = ctl.arm.snapshot()[0]
    time.sleep(0.1)
    np.testing.assert_allclose(ctl.arm.snapshot()[0], held, atol=1e-6)  # watchdog: it holds
    robot.connect()
    assert robot.move_to(GOAL, timeout_s=5.0).in_fault is False


def test_bad_arguments_and_no_controller():
    with pytest.raises(FieldError, match="port"):
        TcpRobot("127.0.0.1", 0)
    with pytest.raises(DeviceError, match="not connected"):
        TcpRobot("127.0.0.1", 9).send_action(RobotAction(HOME))
    with pytest.raises(DeviceError, match="refused.*fake_robot_controller"):
        TcpRobot("127.0.0.1", 9).connect()
    with FakeRobotController(lifetime_s=30.0) as ctl, TcpRobot("127.0.0.1", ctl.port) as robot:
        with pytest.raises(FieldError, match="6 finite angles"):
            robot.send_action(RobotAction(np.array([0.0, math.nan, 0, 0, 0, 0])))
        assert ctl.handle(b"SET 1 2", None).startswith("ERR 2")
        assert ctl.handle(b"SET 1 2 3 4 5 nan", None).startswith("ERR 3")
        assert ctl.handle(b"\xff", None).startswith("ERR 1")
