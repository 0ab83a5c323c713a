"""Field-by-field equality of the file dataclasses, for round-trip tests.

Every field of the dataclass is compared (taken from `dataclasses.fields`, so a field added
later is compared too, and a reader that forgets it fails): arrays by dtype, shape and value
(NaN equal to NaN), dicts of arrays (cube masks) key by key, the rest with `==`.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def _same_value(name: str, got, want) -> None:
    if want is None or got is None:
        assert got is None and want is None, f"{name}: read back {type(got).__name__}, wrote {type(want).__name__}"
    elif isinstance(want, np.ndarray):
        assert isinstance(got, np.ndarray), f"{name}: read back {type(got).__name__}, not an array"
        assert got.dtype == want.dtype, f"{name}: dtype {got.dtype}, wrote {want.dtype}"
        assert got.shape == want.shape, f"{name}: shape {got.shape}, wrote {want.shape}"
        np.testing.assert_array_equal(got, want, err_msg=name)
    elif dataclasses.is_dataclass(want) and not isinstance(want, type):
        assert_same(got, want)  # e.g. the scan's geometry, field by field, types included
    elif isinstance(want, (bool, int, float, str)):
        # plain Python values come back as such (not numpy scalars), so they serialise as JSON
        assert type(got) is type(want), f"{name}: read back {type(got).__name__}, wrote {type(want).__name__}"
        assert got == want, f"{name}: read back {got!r}, wrote {want!r}"
    elif isinstance(want, dict) and any(isinstance(v, np.ndarray) for v in want.values()):
        assert set(got) == set(want), f"{name}: keys {sorted(got)}, wrote {sorted(want)}"
        for k in want:
            _same_value(f"{name}[{k!r}]", got[k], want[k])
    else:
        assert got == want, f"{name}: read back {got!r}, wrote {want!r}"


def assert_same(got, want, skip: tuple[str, ...] = ()) -> list[str]:
    """Assert every field of dataclass `got` equals the one of `want`; return the names compared."""
    assert type(got) is type(want), (type(got), type(want))
    names = [f.name for f in dataclasses.fields(want) if f.name not in skip]
    for name in names:
        _same_value(name, getattr(got, name), getattr(want, name))
    return names
