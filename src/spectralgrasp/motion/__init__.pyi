from .arm import DEFAULT_TOOL_LENGTH_MM, JOINT_LIMITS_RAD, JOINT_NAMES, JOINT_SPEED_LIMITS_RAD_S
from .calibration import fit_table_to_robot, load_robot_calibration, parse_points
from .kinematics import DEFAULT_WORKSPACE, READY_Q_RAD, DownwardIK, Workspace, forward_tool_mm, solve_ik
from .lqt import LQTWeights, track_waypoints
from .timing import CartesianLimits
from .trajectory import pick_waypoints, plan_pick, plan_trajectory

__all__ = [
    "CartesianLimits",
    "DEFAULT_TOOL_LENGTH_MM",
    "DEFAULT_WORKSPACE",
    "DownwardIK",
    "JOINT_LIMITS_RAD",
    "JOINT_NAMES",
    "JOINT_SPEED_LIMITS_RAD_S",
    "LQTWeights",
    "READY_Q_RAD",
    "Workspace",
    "fit_table_to_robot",
    "forward_tool_mm",
    "load_robot_calibration",
    "parse_points",
    "pick_waypoints",
    "plan_pick",
    "plan_trajectory",
    "solve_ik",
    "track_waypoints",
]
