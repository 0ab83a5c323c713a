"""The simulated arm in the cell: Robot interface, tracking, a pick, an unreachable target."""

import json

import numpy as np
import pytest

from spectralgrasp.cell.arm_executor import ArmExecutor
from spectralgrasp.cell.sim_robot import SimRobot, arm_cell
from spectralgrasp.cell.streaming import via_points
from spectralgrasp.devices.robot import Robot, RobotAction
from spectralgrasp.errors import DeviceError
from spectralgrasp.world.scenes import make_scene


@pytest.fixture(scope="module")
def cell():
    scene = make_scene(seed=2, layout="discrete", n_pieces=2, dyes=("black",))
    c = arm_cell(scene)
    c.settle(0.2)
    return c


def test_sim_robot_is_a_robot_and_guards_its_limits(cell):
    r = cell.robot
    assert isinstance(r, Robot)
    obs = r.get_observation()
    assert obs.joint_positions_rad.shape == (6,) and not obs.in_fault
    # the tool centre is reported in the robot base frame: the layout's transform of the cup face
    np.testing.assert_allclose(cell.layout.base_to_table(obs.tool_xyz_mm), cell.cup_face_mm(), atol=1e-6)
    fresh = SimRobot(cell)
    with pytest.raises(DeviceError):
        fresh.get_observation()
    fresh.connect()
    q = obs.joint_positions_rad.copy()
    q[0] = 4.0  # J1 beyond +-170 deg
    fresh.send_action(RobotAction(q))
    o = fresh.get_observation()
    assert o.in_fault and "J1" in o.fault_reason
    with pytest.raises(DeviceError):
        fresh.send_action(RobotAction(obs.joint_positions_rad))


def test_arm_picks_a_piece_into_its_bin_tracking_within_10_mm(cell):
    p = cell.scene0.pieces[0]
    r = ArmExecutor(cell).execute(cell, (p.x_mm, p.y_mm), p.fibre)
    cell.settle(0.4)
    assert r.ok and r.carried == (p.sample_id,)
    assert cell.where(p.sample_id) == f"bin:{p.fibre}"
    assert cell.where(cell.scene0.pieces[1].sample_id) == "table"
    assert 0.0 < r.tracking_error_mm < 10.0
    assert r.fov_exit_s is not None and 0.5 < r.fov_exit_s < r.duration_s < 8.0
    assert not cell.layout.in_field_of_view(r.path_mm[-1])  # parked out of the PRISM's view


def test_unreachable_target_is_skipped_with_a_reason_before_moving(cell):
    before = cell.robot.get_observation().joint_positions_rad.copy()
    t0 = cell.time_s
    r = ArmExecutor(cell).execute(cell, (700.0, 0.0), "wool")  # ~980 mm from the base axis
    assert not r.ok and r.reason.startswith("unreachable") and "reach" in r.reason
    assert cell.time_s == t0
    np.testing.assert_allclose(cell.robot.get_observation().joint_positions_rad, before)


def test_transit_over_the_base_goes_round_it():
    a, b = np.array([250.0, -300.0, 150.0]), np.array([250.0, 300.0, 150.0])
    assert via_points(a, b) == []  # in front of the base: straight
    a2, b2 = np.array([-150.0, -250.0, 150.0]), np.array([-150.0, 250.0, 150.0])
    v = via_points(a2, b2)
    assert v and all(np.hypot(*p[:2]) >= 220.0 for p in v)


@pytest.mark.slow
def test_sorting_experiment_command_with_the_arm(tmp_path):
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app

    out = tmp_path / "s.json"
    res = CliRunner().invoke(
        app,
        ["experiment", "sorting", "--scenario", "discrete", "--perception", "oracle", "--quick", "--json", str(out)],
    )
    assert res.exit_code == 0, res.output
    d = json.loads(out.read_text())
    for k in (
        "scenario",
        "sensor",
        "pieces",
        "trials",
        "overall",
        "per_material",
        "picks_per_hour",
        "failures",
        "accounted_for",
    ):
        assert k in d
    assert set(d["failures"]) == {"misclassified", "missed", "double_pick", "dropped", "unreachable", "abstained"}
    assert d["accounted_for"] is True and d["pieces"] == 13
    assert (tmp_path / "s.png").stat().st_size > 1000
