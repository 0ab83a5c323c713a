"""The cube: raw scans in, calibrated and distortion-corrected reflectance on a metric grid out.

>>> from spectralgrasp.cube import WORKING_HEIGHT_MM, ExactModel, PrismGeometry, default_grid
>>> grid = default_grid(ExactModel(PrismGeometry()))
>>> grid.x_mm.shape, grid.y_mm.shape
((512,), (871,))
>>> PrismGeometry().working_height_mm == WORKING_HEIGHT_MM
True
"""

import lazy_loader as _lazy

# The public names, imported from their modules on first use (the stub `__init__.pyi` lists them):
# `import spectralgrasp.cube` stays cheap, and tools and type checkers see every name.
__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
