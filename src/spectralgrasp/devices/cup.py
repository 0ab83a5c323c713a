"""The suction cup's size: the one number perception, the cell and the experiments share.

The paper's end effector is a Bernoulli cup with a screen net on its outlet; it gives no diameter.
30 mm is assumed for the ~50 mm textile pieces (`docs/reference-data.md`, "Bernoulli gripper": assumed,
unverified). Everything that depends on the cup's size takes it from here by default and passes it
on, so a different cup is one argument: `SuctionConfig(cup_diameter_mm=...)` for perception alone,
`SortingSetup(cup_diameter_mm=...)` (`experiment sorting --cup-diameter-mm`) for a whole cell, whose
force model (cell.cup.CupParams), perceivers and decider then all use it.

>>> CUP_DIAMETER_MM / 2
15.0
"""

from __future__ import annotations

CUP_DIAMETER_MM = 30.0  # assumed (see the module docstring); a parameter everywhere it is used

__all__ = ["CUP_DIAMETER_MM"]
