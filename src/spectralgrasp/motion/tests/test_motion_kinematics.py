"""IK for a downward tool (mink): a grid of table points is reached, checked with the DH formula;
unreachable targets come back with a reason."""

import math

import numpy as np
import pytest

from spectralgrasp.motion.arm import JOINT_LIMITS_RAD, dh_forward
from spectralgrasp.motion.kinematics import READY_Q_RAD, Workspace, solve_ik

TOOL_MM = 100.0


def _check_pose(q, target, yaw=0.0, tol_mm=0.02):
    T = dh_forward(q, TOOL_MM)  # independent of the MuJoCo model mink iterated on
    assert np.linalg.norm(T[:3, 3] - target) < tol_mm
    assert np.allclose(T[:3, 2], [0, 0, -1], atol=1e-3)  # tool straight down
    assert np.allclose(T[:3, 0], [math.cos(yaw), math.sin(yaw), 0], atol=1e-3)
    assert np.all(q >= JOINT_LIMITS_RAD[:, 0] - 1e-9) and np.all(q <= JOINT_LIMITS_RAD[:, 1] + 1e-9)


@pytest.mark.parametrize("z", [0.0, 60.0])
def test_ik_reaches_a_grid_of_table_points(z):
    # 200..420 mm out, +-220 mm across: up to 474 mm from the base, inside the 541 mm reach.
    for x in np.linspace(200.0, 420.0, 6):
        for y in np.linspace(-220.0, 220.0, 6):
            target = np.array([x, y, z])
            r = solve_ik(target, 0.0, READY_Q_RAD, tool_length_mm=TOOL_MM)
            assert r.ok, (target, r.reason)
            assert r.reason == "" and r.error_mm <= 0.01
            _check_pose(r.q, target)


def test_yaw_is_honoured():
    target = np.array([320.0, 80.0, 20.0])
    for yaw in (-1.2, 0.4, 2.5):
        r = solve_ik(target, yaw, tool_length_mm=TOOL_MM)
        assert r.ok, r.reason
        _check_pose(r.q, target, yaw)


def test_warm_start_gives_a_continuous_joint_path():
    q = solve_ik([250.0, -150.0, 30.0], 0.0, tool_length_mm=TOOL_MM).q
    for y in np.linspace(-150.0, 150.0, 61):  # 5 mm steps
        r = solve_ik([250.0, y, 30.0], 0.0, q, tool_length_mm=TOOL_MM)
        assert r.ok, r.reason
        assert np.max(np.abs(r.q - q)) < math.radians(3.0)  # no branch flip
        q = r.q


@pytest.mark.parametrize(
    "target, words",
    [
        ([560.0, 0.0, -250.0], "beyond reach"),
        ([700.0, 0.0, 0.0], "x = 700.0 mm is outside the workspace"),
        ([0.0, 30.0, 100.0], "from the J1 axis"),
        ([float("nan"), 0.0, 0.0], "not a finite"),
    ],
)
def test_unreachable_target_is_skipped_with_a_reason(target, words):
    r = solve_ik(target, 0.0, tool_length_mm=TOOL_MM)
    assert not r.ok and words in r.reason


def test_target_behind_the_base_fails_on_the_j1_limit():
    # Within the reach sphere but straight behind the base: J1 would need 180 deg (range +-170).
    r = solve_ik([-300.0, 0.0, 50.0], 0.0, tool_length_mm=TOOL_MM)
    assert not r.ok and "no joint solution" in r.reason and "J1 at the joint limit" in r.reason and r.error_mm > 1.0


def test_custom_workspace_bounds_the_table():
    ws = Workspace(z_mm=(10.0, 500.0))
    r = solve_ik([300.0, 0.0, 0.0], 0.0, tool_length_mm=TOOL_MM, workspace=ws)
    assert not r.ok and "z = 0.0 mm is outside" in r.reason
    assert solve_ik([300.0, 0.0, 20.0], 0.0, tool_length_mm=TOOL_MM, workspace=ws).ok
