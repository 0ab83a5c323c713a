"""Motion: the arm model, inverse kinematics, LQT trajectories, limits and time scaling.

arm.py          NACHI MZ04-class arm (MJCF in assets/mz04.xml, DH forward kinematics, limits)
kinematics.py   solve_ik: downward-tool IK with mink, reachability and workspace checks
lqt.py          finite-horizon linear quadratic tracking of sparse waypoints at 100 Hz
timing.py       velocity / acceleration / jerk checks, segment times and time scaling (ruckig)
trajectory.py   waypoints -> LQT -> IK per sample -> JointTrajectory (JSON); the pick waypoints
calibration.py  camera (table frame) -> robot base transform from point pairs (Kabsch)
"""
