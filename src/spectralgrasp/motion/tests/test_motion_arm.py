"""The arm model: MuJoCo's forward kinematics of assets/mz04.xml against the DH formula and against
poses measured on a real MZ04D."""

import math

import mujoco
import numpy as np
import pytest

from spectralgrasp.motion.arm import (
    JOINT_LIMITS_RAD,
    JOINT_NAMES,
    arm_mjcf,
    arm_model,
    attach_arm,
    dh_forward,
)

# Teach-pendant readings of a NACHI MZ04D, tool offset zero: joints (deg) -> flange x, y, z (mm) and
# the pendant's orientation triple (deg), R = Rz(first) Ry(second) Rx(third). From the RobotKinematics
# project, docs/preset_references/nachi-mz04d.md (points 1, 4, 6, 8, 10, 12, 15, 19, 20, 21), the data
# the docs/reference-data.md DH table was fitted to. Independent of our model: measured on a robot.
TEACH_POINTS = [
    (
        (28.1579, -18.8069, 163.839, -0.710019, 35.8922, 152.731),
        (339.15, 182.108, 571.95),
        (0.301758, -1.00829, 0.060508),
    ),
    (
        (28.1557, -13.0437, 163.841, -0.710019, 35.8898, 152.727),
        (316.881, 170.172, 609.464),
        (0.129697, -6.10352, 2.76823),
    ),
    (
        (28.1557, -18.8049, 180.206, -0.710019, 35.8898, 152.727),
        (255.728, 137.446, 598.296),
        (-0.835413, -15.4284, 7.91414),
    ),
    ((28.1557, -18.8049, 163.841, 34.0763, 35.8898, 152.727), (355.761, 163.565, 567.837), (29.5244, 3.54526, 19.2647)),
    (
        (28.1557, -18.8049, 163.841, -0.714615, 69.0539, 152.727),
        (304.422, 163.866, 559.622),
        (-4.14049, -30.099, 16.8315),
    ),
    (
        (28.1557, -18.8029, 163.841, -0.710019, 35.8898, 200.78),
        (339.126, 182.077, 571.996),
        (48.3522, -0.72722, -0.711033),
    ),
    (
        (31.122, -16.8986, 160.187, 21.2041, 48.5086, 133.088),
        (339.088, 181.928, 572.142),
        (-0.0238987, -0.00493311, 18.4547),
    ),
    (
        (23.2932, -15.8386, 159.494, -35.6112, 53.2523, 185.217),
        (339.119, 182.571, 571.895),
        (6.5187, -18.922, -23.4265),
    ),
    (
        (-0.00219726, 0.00430813, 179.996, 0.00459559, 0.0046875, -0.000121055),
        (234.998, -0.00901241, 692.029),
        (-179.995, 0.00212387, -2.86984e-08),
    ),
    (
        (0, 90.002, -0.00217014, 0.00459559, -0.00234375, 6.05273e-05),
        (351.991, 4.50987e-07, 624.996),
        (-61.782, -89.9947, -118.218),
    ),
]


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _mujoco_site_pose(model, q, site):
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    return data.site(site).xpos * 1000.0, data.site(site).xmat.reshape(3, 3).copy()


def _angle(Ra, Rb):
    return math.acos(min(1.0, max(-1.0, (np.trace(Ra.T @ Rb) - 1) / 2)))


@pytest.mark.parametrize("joints_deg, xyz_mm, zyx_deg", TEACH_POINTS)
def test_flange_matches_measured_mz04d_poses(joints_deg, xyz_mm, zyx_deg):
    q = np.deg2rad(joints_deg)
    R_meas = _rz(math.radians(zyx_deg[0])) @ _ry(math.radians(zyx_deg[1])) @ _rx(math.radians(zyx_deg[2]))
    p, R = _mujoco_site_pose(arm_model(), q, "flange")
    assert np.linalg.norm(p - np.array(xyz_mm)) < 0.05  # the source's fit: <= 0.035 mm
    assert math.degrees(_angle(R, R_meas)) < 0.02


def test_mujoco_model_equals_dh_formula_at_random_poses():
    rng = np.random.default_rng(3)
    L = 123.0
    model = arm_model(tool_length_mm=L)
    for _ in range(20):
        q = rng.uniform(JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1])
        T = dh_forward(q)
        p, R = _mujoco_site_pose(model, q, "flange")
        assert np.allclose(p, T[:3, 3], atol=1e-6) and np.allclose(R, T[:3, :3], atol=1e-9)
        p_tool, R_tool = _mujoco_site_pose(model, q, "tool")
        assert np.allclose(p_tool, dh_forward(q, L)[:3, 3], atol=1e-6)
        assert np.allclose(p_tool - p, L * R[:, 2], atol=1e-6)  # the tool is L along the flange z


def test_joint_names_and_limits_are_the_reference_ones():
    model = arm_model()
    assert tuple(model.joint(i).name for i in range(model.njnt)) == JOINT_NAMES
    assert tuple(model.actuator(i).name for i in range(model.nu)) == JOINT_NAMES
    assert np.allclose(model.jnt_range, JOINT_LIMITS_RAD, atol=1e-5)
    assert np.allclose(np.rad2deg(model.jnt_range[1]), [-145, 90], atol=1e-3)


def test_attached_arm_keeps_ranges_and_kinematics_in_a_degree_scene():
    parent = mujoco.MjSpec.from_string(
        '<mujoco><compiler angle="degree"/><worldbody><geom type="plane" size="1 1 0.1"/></worldbody></mujoco>'
    )
    base_mm = np.array([100.0, -50.0, 20.0])
    yaw = math.radians(30)
    attach_arm(
        parent,
        pos_mm=base_mm,
        quat_wxyz=(math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)),
        prefix="arm/",
        tool_length_mm=90.0,
    )
    model = parent.compile()
    jid = [model.joint(f"arm/{n}").id for n in JOINT_NAMES]
    assert np.allclose(model.jnt_range[jid], JOINT_LIMITS_RAD, atol=1e-5)
    q = np.deg2rad([10, 40, 20, 5, -60, 15])
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[jid]] = q
    mujoco.mj_kinematics(model, data)
    expected = base_mm + _rz(yaw) @ dh_forward(q, 90.0)[:3, 3]
    assert np.allclose(data.site("arm/tool").xpos * 1000.0, expected, atol=1e-6)


def test_mjcf_string_round_trips():
    model = mujoco.MjModel.from_xml_string(arm_mjcf(tool_length_mm=150.0))
    q = np.deg2rad([0, 60, 10, 0, -70, 0])
    p, _ = _mujoco_site_pose(model, q, "tool")
    assert np.allclose(p, dh_forward(q, 150.0)[:3, 3], atol=1e-6)
