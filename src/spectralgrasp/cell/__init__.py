"""The sorting cell: robot interface, the simulated MuJoCo cell, and the sorting loop."""

import os

# Headless rendering: MuJoCo picks its GL backend when it is first imported, so say it here, before
# any cell module imports mujoco (osmesa works too: MUJOCO_GL=osmesa).
os.environ.setdefault("MUJOCO_GL", "egl")
