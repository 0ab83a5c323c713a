"""Datasets: simulated labelled scenes split by physical sample, piece sets, and public scenes.

>>> import numpy as np
>>> from spectralgrasp.datasets import piece_means
>>> instances = np.zeros((30, 30), int); targets = np.zeros((30, 30), int)
>>> means, classes = piece_means(np.ones((30, 30, 2)), instances, targets, min_px=10)
>>> means.tolist(), classes.tolist()
([[1.0, 1.0]], [0])
"""

import lazy_loader as _lazy

# The public names, imported from their modules on first use (the stub `__init__.pyi` lists them):
# `import spectralgrasp.datasets` stays cheap, and tools and type checkers see every name.
__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
