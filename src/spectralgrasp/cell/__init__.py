"""The sorting cell: the simulated MuJoCo cell, the executors, the perceivers and the sorting loop.

>>> from spectralgrasp.cell import CellLayout, fibre_bins
>>> fibre_bins(CellLayout())
{'linen': 'linen', 'wool': 'wool', 'silk': 'silk', 'acetate': 'acetate'}
"""

import os

# Headless rendering: MuJoCo picks its GL backend when it is first imported, so say it here, before
# any cell module imports mujoco (osmesa works too: MUJOCO_GL=osmesa).
os.environ.setdefault("MUJOCO_GL", "egl")

import lazy_loader as _lazy

# The public names, imported from their modules on first use (the stub `__init__.pyi` lists them):
# `import spectralgrasp.cell` stays cheap, and tools and type checkers see every name.
__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
