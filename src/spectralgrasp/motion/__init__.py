"""Motion: the arm model, inverse kinematics, LQT trajectories, limits and time scaling.

arm.py          NACHI MZ04-class arm (MJCF in assets/mz04.xml, DH forward kinematics, limits)
kinematics.py   solve_ik: downward-tool IK with mink, reachability and workspace checks
lqt.py          finite-horizon linear quadratic tracking of sparse waypoints at 100 Hz
timing.py       velocity / acceleration / jerk checks, segment times and time scaling (ruckig)
trajectory.py   waypoints -> LQT -> IK per sample -> JointTrajectory (JSON); the pick waypoints
calibration.py  camera (table frame) -> robot base transform from point pairs (Kabsch)

>>> import numpy as np
>>> from spectralgrasp.motion import track_waypoints
>>> r = track_waypoints(np.array([[0.0, 0, 0], [100.0, 0, 0]]), np.array([0.0, 1.0]))
>>> r.rate_hz, bool(abs(r.p_mm[-1, 0] - 100.0) < 1.0)
(100.0, True)
"""

import lazy_loader as _lazy

# The public names, imported from their modules on first use (the stub `__init__.pyi` lists them):
# `import spectralgrasp.motion` stays cheap, and tools and type checkers see every name.
__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
