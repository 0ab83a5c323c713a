"""Perception: corrected Cube -> pixel probabilities -> objects -> suction points -> next pick.

Stages (one module each) pass the small frozen dataclasses of `perception.types`; `perceive` runs
them all.

>>> from spectralgrasp.perception import DecisionConfig, decide
>>> decide([], DecisionConfig()).reason
'nothing to pick: no pieces seen'
"""

import lazy_loader as _lazy

# The public names, imported from their modules on first use (the stub `__init__.pyi` lists them):
# `import spectralgrasp.perception` stays cheap, and tools and type checkers see every name.
__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
