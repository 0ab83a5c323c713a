"""Run records: an append-only, crash-safe MCAP log of what the cell did (its replay is cell.replay).

>>> from spectralgrasp.records import FORMAT
>>> FORMAT
'spectralgrasp-run/1'
"""

import lazy_loader as _lazy

# The public names, imported from their modules on first use (the stub `__init__.pyi` lists them):
# `import spectralgrasp.records` stays cheap, and tools and type checkers see every name.
__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
