"""Devices: what the cell talks to, each behind a small protocol, simulated or real.

The protocols (`LineCamera`, `ScanServo`, `ScanStage`, `SuctionCup`, `Robot`) are all the rest of the
code sees; `load_config` reads the TOML file that picks the simulated or the real driver per device.

>>> import numpy as np
>>> from spectralgrasp.devices import CUP_DIAMETER_MM, RobotAction
>>> RobotAction(np.zeros(6)).joint_positions_rad.shape
(6,)
>>> CUP_DIAMETER_MM
30.0
"""

import lazy_loader as _lazy

# The public names, imported from their modules on first use (the stub `__init__.pyi` lists them):
# `import spectralgrasp.devices` stays cheap, and tools and type checkers see every name.
__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
