"""ArmExecutor's own checks, on a kinematic Robot double (no physics): the arm follows every set-point
exactly, except where a test makes it fall short or go quiet."""

from types import SimpleNamespace

import numpy as np
import pytest

from spectralgrasp.cell.arm_executor import ArmExecutor
from spectralgrasp.cell.layout import CellLayout
from spectralgrasp.devices.robot import RobotObservation
from spectralgrasp.devices.sim_suction import SimulatedSuctionCup
from spectralgrasp.errors import DeviceError, DeviceTimeout
from spectralgrasp.motion.arm import DEFAULT_TOOL_LENGTH_MM
from spectralgrasp.motion.kinematics import forward_tool_mm, solve_ik

LAYOUT = CellLayout()


class KinematicArm:
    """A Robot whose tool is where forward kinematics puts the set-point, `short_mm` lower, and whose
    clock advances one period per set-point (stops after `quiet_after` set-points)."""

    in_process = True  # no I/O: called directly, like the simulated arm
    joint_names = ("J1", "J2", "J3", "J4", "J5", "J6")

    def __init__(self, short_mm=0.0, quiet_after=None):
        start = LAYOUT.table_to_base((*LAYOUT.ready_xy_mm, LAYOUT.transit_height_mm))
        self.q = solve_ik(start, tool_length_mm=DEFAULT_TOOL_LENGTH_MM).q
        self.t, self.n, self.short_mm, self.quiet_after = 0.0, 0, short_mm, quiet_after

    def connect(self):
        pass

    def disconnect(self):
        pass

    def send_action(self, action):
        self.q = np.asarray(action.joint_positions_rad, float).copy()
        self.n += 1
        if self.quiet_after is None or self.n <= self.quiet_after:
            self.t += 0.01

    def get_observation(self):
        p = forward_tool_mm(self.q, tool_length_mm=DEFAULT_TOOL_LENGTH_MM) - np.array([0.0, 0.0, self.short_mm])
        return RobotObservation(self.q.copy(), np.zeros(6), p, self.t)


def _executor(arm, **kw):
    cup = SimulatedSuctionCup()  # a valve without a part-present switch: the descent goes to the stand-off
    cup.connect()
    cell = SimpleNamespace(layout=LAYOUT, tool_length_mm=DEFAULT_TOOL_LENGTH_MM, control_dt_s=0.01, robot=arm)
    return ArmExecutor(cell, cup=cup, **kw), cup


def test_a_pick_on_any_robot_and_cup_streams_one_setpoint_per_state():
    arm = KinematicArm()
    ex, cup = _executor(arm)
    r = ex.execute(ex.cell, (0.0, 0.0), "wool")
    assert r.ok and r.tracking_error_mm < 1.0 and r.carried == ()  # no simulation truth to record
    assert r.duration_s == pytest.approx(arm.n * 0.01)  # the controller's clock: one period per set-point
    assert cup.switch_count == 2 and not cup.is_active()  # on above the piece, off over the bin
    end = LAYOUT.base_to_table(arm.get_observation().tool_xyz_mm)
    assert np.allclose(end[:2], LAYOUT.bin("wool").centre_mm, atol=1.0)
    assert min(p[2] for p in r.path_mm) == pytest.approx(3.0, abs=0.5)  # no switch: down to the stand-off


def test_an_arm_that_stops_short_of_its_goal_is_a_device_timeout():
    ex, _ = _executor(KinematicArm(short_mm=5.0))  # within the 25 mm tracking limit, outside the 3 mm goal
    with pytest.raises(DeviceTimeout, match="goal not reached: tool 5.0 mm from .* after 0.5 s"):
        ex.execute(ex.cell, (0.0, 0.0), "wool")


def test_an_arm_far_from_its_setpoint_is_a_device_error():
    ex, _ = _executor(KinematicArm(short_mm=30.0))
    with pytest.raises(DeviceError, match="does not reach its set-point: tool 30.0 mm"):
        ex.execute(ex.cell, (0.0, 0.0), "wool")


def test_a_controller_whose_clock_stops_is_a_device_timeout():
    ex, _ = _executor(KinematicArm(quiet_after=20), state_timeout_s=0.05)
    with pytest.raises(DeviceTimeout, match="no new state within 0.05 s after a set-point"):
        ex.execute(ex.cell, (0.0, 0.0), "wool")
