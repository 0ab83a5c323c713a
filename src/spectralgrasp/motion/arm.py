"""The 6-axis arm: a NACHI MZ04-class manipulator with a downward Bernoulli suction tool.

Kinematics (standard Denavit-Hartenberg, T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), joint angles in
the controller's own convention with no offsets):

    joint   d (mm)   a (mm)   alpha (deg)   range (deg)   max speed (deg/s, UNVERIFIED)
    J1      340      0        +90           -170 / +170   480
    J2      0        260      0             -145 / +90    460
    J3      0        25       +90           -125 / +280   520
    J4      280      0        -90           -190 / +190   560
    J5      0        0        +90           -120 / +120   560
    J6      72       0        0             -360 / +360   900

Source: docs/reference-data.md ("Arm: NACHI MZ04 class"), which takes the DH table and the
joint ranges from the RobotKinematics project (github.com/gstorm-b/RobotKinematics,
docs/preset_references/nachi-mz04d.md: the table reproduces 21 teach-pendant poses of a real MZ04D
to <= 0.035 mm; the ranges were read off the same teach pendant). The joint speeds are the
catalogue figures quoted there and are marked unverified; the joint accelerations are not published
at all, so `JOINT_ACCEL_LIMITS_RAD_S2` is an assumption (each joint reaches its top speed in 0.25 s).

In this convention J2 = +90 deg puts the upper arm vertical and J3 = 0 the forearm horizontal
(the pendant's reference pose, pose 21 of the source); at all-zero the upper arm points along +x.
Reach from the J2 axis to the wrist centre: 260 + sqrt(25^2 + 280^2) ~ 541 mm.

The model itself is `assets/mz04.xml` (MJCF, metres); `arm_spec()` loads it and sets the tool
length, `attach_arm()` puts it into a bigger scene with MjSpec attach. Sites: "flange" (centre of the
J6 flange, z out of it) and "tool" (the cup's face, `tool_length_mm` further along the flange z). The
tool points down when the tool site's z axis is world -z. Joint (and position-actuator) names are
J1..J6, prefixed when attached with a prefix. The bodies are gravity-compensated and the servos'
gains are in the MJCF; `position_command` turns a trajectory sample (q, qdot) into their ctrl.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from spectralgrasp.errors import FieldError

JOINT_NAMES: tuple[str, ...] = ("J1", "J2", "J3", "J4", "J5", "J6")

# Standard DH table (mm, rad), one row per joint: d, a, alpha. No joint offsets.
DH_D_MM = np.array([340.0, 0.0, 0.0, 280.0, 0.0, 72.0])
DH_A_MM = np.array([0.0, 260.0, 25.0, 0.0, 0.0, 0.0])
DH_ALPHA_RAD = np.deg2rad([90.0, 0.0, 90.0, -90.0, 90.0, 0.0])

JOINT_LIMITS_RAD = np.deg2rad(
    np.array(
        [
            [-170.0, 170.0],
            [-145.0, 90.0],
            [-125.0, 280.0],
            [-190.0, 190.0],
            [-120.0, 120.0],
            [-360.0, 360.0],
        ]
    )
)
# Catalogue top speeds, UNVERIFIED (docs/reference-data.md); for comparison a Fanuc LR Mate 200iD has
# 450, 380, 520, 550, 545, 1000 deg/s.
JOINT_SPEED_LIMITS_RAD_S = np.deg2rad(np.array([480.0, 460.0, 520.0, 560.0, 560.0, 900.0]))
# Not published: ASSUMED, top speed reached in 0.25 s.
JOINT_ACCEL_LIMITS_RAD_S2 = JOINT_SPEED_LIMITS_RAD_S / 0.25

SHOULDER_HEIGHT_MM = 340.0  # J2 axis above the base (J1 and J2 axes intersect)
REACH_MM = 260.0 + math.hypot(25.0, 280.0)  # J2 axis -> wrist centre, fully stretched
FLANGE_MM = 72.0  # wrist centre -> flange face

# The Bernoulli cup's face below the flange. The paper gives no tool drawing: ASSUMED 100 mm
# (a 30 mm cup on a short stem), a parameter of every function here.
DEFAULT_TOOL_LENGTH_MM = 100.0
_CUP_THICKNESS_MM = 8.0

ASSET_PATH = Path(__file__).with_name("assets") / "mz04.xml"


def mjcf_path() -> Path:
    """Path of the arm's MJCF (tool length `DEFAULT_TOOL_LENGTH_MM`)."""
    return ASSET_PATH


def arm_spec(tool_length_mm: float = DEFAULT_TOOL_LENGTH_MM):
    """The arm as a `mujoco.MjSpec`, the tool site `tool_length_mm` below the flange face."""
    import mujoco

    if not (_CUP_THICKNESS_MM + 1.0 <= tool_length_mm <= 500.0):
        raise FieldError(
            "motion.arm.arm_spec",
            "tool_length_mm",
            f"tool_length_mm: {tool_length_mm} is outside [{_CUP_THICKNESS_MM + 1:.0f}, 500] mm",
        )
    spec = mujoco.MjSpec.from_file(str(ASSET_PATH))
    L = tool_length_mm / 1000.0
    cup = _CUP_THICKNESS_MM / 1000.0
    stem = spec.geom("tool_stem")
    stem.size = [stem.size[0], (L - cup) / 2, 0.0]
    stem.pos = [0.0, 0.0, (L - cup) / 2]
    spec.geom("tool_cup").pos = [0.0, 0.0, L - cup / 2]
    spec.site("tool").pos = [0.0, 0.0, L]
    body = spec.body("tool")
    body.ipos = [0.0, 0.0, L / 2]
    return spec


def arm_mjcf(tool_length_mm: float = DEFAULT_TOOL_LENGTH_MM) -> str:
    """The arm's MJCF as a string (for `<include>`-free composition or saving)."""
    return arm_spec(tool_length_mm).to_xml()


def arm_model(tool_length_mm: float = DEFAULT_TOOL_LENGTH_MM):
    """The compiled arm alone (`mujoco.MjModel`): the robot base frame is its world frame."""
    return arm_spec(tool_length_mm).compile()


def attach_arm(
    parent,
    pos_mm=(0.0, 0.0, 0.0),
    quat_wxyz=(1.0, 0.0, 0.0, 0.0),
    prefix: str = "arm/",
    tool_length_mm: float = DEFAULT_TOOL_LENGTH_MM,
):
    """Attach the arm (bodies, joints, sites, actuators) to `parent` (a `mujoco.MjSpec`) at a frame
    of its world body: the robot base at `pos_mm`, rotated by `quat_wxyz`. Names get `prefix`
    ("arm/J1", "arm/tool"); returns the frame. Joint ranges stay in radians whatever the parent's
    angle unit (the arm's quats and ranges are unit-free or radian)."""
    frame = parent.worldbody.add_frame(pos=np.asarray(pos_mm, float) / 1000.0, quat=np.asarray(quat_wxyz, float))
    parent.attach(arm_spec(tool_length_mm), frame=frame, prefix=prefix)
    return frame


def dh_forward(q_rad, tool_length_mm: float = 0.0) -> np.ndarray:
    """Forward kinematics straight from the DH table: the 4 x 4 pose (mm) of the flange face
    (tool_length_mm = 0) or of a point that far out along the flange z, in the robot base frame."""
    q = np.asarray(q_rad, dtype=float)
    T = np.eye(4)
    for qi, d, a, al in zip(q, DH_D_MM, DH_A_MM, DH_ALPHA_RAD):
        ct, st, ca, sa = math.cos(qi), math.sin(qi), math.cos(al), math.sin(al)
        T = T @ np.array(
            [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
        )
    if tool_length_mm:
        tool = np.eye(4)
        tool[2, 3] = tool_length_mm
        T = T @ tool
    return T


def position_command(model, q_ref_rad, qdot_ref_rad_s=None, prefix: str = "") -> np.ndarray:
    """The ctrl values (J1..J6 position actuators named prefix + "J1", ...) that make MuJoCo's
    position servo, force = kp (ctrl - q) - kv qdot, act as PD on the tracking error with velocity
    feed-forward: ctrl = q_ref + (kv / kp) qdot_ref. Gains are read from `model`."""
    q = np.asarray(q_ref_rad, float)
    if qdot_ref_rad_s is None:
        return q.copy()
    ids = [model.actuator(prefix + n).id for n in JOINT_NAMES]
    kp = model.actuator_gainprm[ids, 0]
    kv = -model.actuator_biasprm[ids, 2]
    return q + kv / kp * np.asarray(qdot_ref_rad_s, float)
