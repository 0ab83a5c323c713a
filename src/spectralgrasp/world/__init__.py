"""The simulated world: textile materials (fibre and dye physics), scenes with ground truth, an RGB camera.

>>> from spectralgrasp.world import make_scene
>>> scene = make_scene(seed=0, n_pieces=3)
>>> len(scene.pieces), scene.pieces[0].fibre in ("linen", "wool", "silk", "acetate")
(3, True)
"""

import lazy_loader as _lazy

# The public names, imported from their modules on first use (the stub `__init__.pyi` lists them):
# `import spectralgrasp.world` stays cheap, and tools and type checkers see every name.
__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
