"""Is this cube reflectance a classifier can read? Checked before perception and classification.

A corrected cube is reflectance: about 0.02 (black cloth) to 0.9 (white), never below 0 by more than
noise, and at most 2 (the reconstruction clips there, docs/reference-data.md "Reference
configuration"). A cube that is not (a dead lamp or a lens cap: all dark; reflectance in percent or
in DN: far above 2; a sign error: negative) still gives every pixel a class, and the classifier is
confident about all of them. So such cubes are refused here, by name, before they reach a model.

Non-finite values inside the valid mask (a damaged file, a NaN band from a dead sensor row that was
not masked) would become NaN features and, through an argmax, a confident class. A band that is
non-finite in most pixels refuses the cube; non-finite pixels are taken out of the valid mask and
counted, so they never get a class and the count is reported.

The checks read a sample of the valid pixels (a few thousand, evenly spaced: ~1 ms) and, for the
non-finite pixels, `NONFINITE_BANDS` bands spread over the range (a NaN pixel or block is NaN in
every band; ~10 ms on a full 871 x 512 x 448 cube). The classifier also drops any classified pixel whose probabilities
come out non-finite (perception.classify), so a NaN in a band the scan skipped cannot slip through.

>>> import numpy as np
>>> from types import SimpleNamespace
>>> cube = SimpleNamespace(reflectance=np.full((8, 8, 4), 0.3, np.float32), valid=np.ones((8, 8), bool))
>>> cube.reflectance[0, 0] = np.nan
>>> check = inspect_reflectance(cube)
>>> check.nonfinite_px, int(check.valid.sum())
(1, 63)
>>> inspect_reflectance(SimpleNamespace(reflectance=np.zeros((8, 8, 4), np.float32), valid=cube.valid))
Traceback (most recent call last):
...
spectralgrasp.errors.FieldError: cube: field 'reflectance': dark: 99 % of the valid pixels reflect under 0.3 % ...
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from spectralgrasp.errors import FieldError

SAMPLE_PX = 1024  # valid pixels read for the range checks (a 1 % fraction is ~4500 values)
NONFINITE_BANDS = 2  # bands read (evenly spread) for the non-finite pixel check
DARK_REFLECTANCE = 0.003  # a cube whose 99th-percentile pixel mean is below this saw no light
NEGATIVE_REFLECTANCE = -0.05  # noise dips below 0 by less than this
MAX_REFLECTANCE = 2.05  # the reconstruction clips at 2
BAD_FRACTION = 0.01  # more sampled values than this out of range: not reflectance


@dataclass(frozen=True)
class ReflectanceCheck:
    """What the checks found: the valid mask without non-finite pixels, and counts."""

    valid: np.ndarray  # bool (H, W)
    nonfinite_px: int  # valid pixels taken out because a value was NaN or inf
    sampled_px: int  # pixels the range checks read

    def to_json(self) -> dict[str, int]:
        return {"nonfinite_px_removed": self.nonfinite_px, "sampled_px": self.sampled_px}


def inspect_reflectance(cube: Any, source: str = "cube") -> ReflectanceCheck:
    """Refuse a cube that is not plausible reflectance (module docstring); the valid mask without its
    non-finite pixels. `cube` has `reflectance` (H, W, B) and `valid` (H, W)."""
    r = cube.reflectance
    valid = np.asarray(cube.valid, bool)
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        raise FieldError(source, "valid", "no valid pixel in the cube", "check the scan and its references")
    pick = idx[np.linspace(0, idx.size - 1, min(SAMPLE_PX, idx.size)).astype(np.int64)]
    sample = np.asarray(r.reshape(-1, r.shape[2])[pick])  # (n, B)
    bad_bands = np.flatnonzero((~np.isfinite(sample)).mean(axis=0) > 0.5)
    if bad_bands.size:
        shown = ", ".join(str(int(b)) for b in bad_bands[:8]) + (" ..." if bad_bands.size > 8 else "")
        raise FieldError(
            source,
            "reflectance",
            f"band(s) {shown} ({bad_bands.size} of {r.shape[2]}) are NaN or inf in most valid pixels",
            "reconstruct the scan again, or drop those bands (reconstruct --bands)",
        )
    finite_rows = sample[np.isfinite(sample).all(axis=1)]
    if finite_rows.shape[0] == 0:
        raise FieldError(source, "reflectance", "every sampled valid pixel has a NaN or inf value")
    values = finite_rows.ravel()
    low = float((values < NEGATIVE_REFLECTANCE).mean())
    if low > BAD_FRACTION:
        raise FieldError(
            source,
            "reflectance",
            f"{low * 100:.1f} % of the sampled values are below {NEGATIVE_REFLECTANCE} (not reflectance: a sign error, "
            "or raw counts minus dark?)",
            "give a corrected reflectance cube (spectralgrasp reconstruct)",
        )
    high = float((values > MAX_REFLECTANCE).mean())
    if high > BAD_FRACTION:
        raise FieldError(
            source,
            "reflectance",
            f"{high * 100:.1f} % of the sampled values are above {MAX_REFLECTANCE:g} (reflectance in percent or in "
            "DN? the reconstruction clips at 2)",
            "give reflectance as a fraction of the white reference (spectralgrasp reconstruct)",
        )
    if np.percentile(finite_rows.mean(axis=1), 99) < DARK_REFLECTANCE:
        raise FieldError(
            source,
            "reflectance",
            f"dark: 99 % of the valid pixels reflect under {DARK_REFLECTANCE * 100:g} % (a dead lamp, a lens cap, "
            "or dark references used as white?)",
            "check the illumination and the white reference, then scan again",
        )
    bands = np.unique(np.linspace(0, r.shape[2] - 1, NONFINITE_BANDS).astype(np.int64))
    finite = np.ones(valid.shape, bool)
    for k in bands:  # one band at a time: a strided read of a few bands, not a pass over the cube
        finite &= np.isfinite(r[:, :, k])
    bad = valid & ~finite
    n_bad = int(bad.sum())
    if n_bad == idx.size:
        raise FieldError(source, "reflectance", "every valid pixel has a NaN or inf value")
    return ReflectanceCheck(valid & ~bad if n_bad else valid, n_bad, int(pick.size))


def with_valid(cube: Any, valid: np.ndarray) -> Any:
    """`cube` with another valid mask (a copy of the small object; the arrays are shared)."""
    if dataclasses.is_dataclass(cube) and not isinstance(cube, type):
        return dataclasses.replace(cube, valid=valid)
    out = copy.copy(cube)
    out.valid = valid
    return out


__all__ = ["ReflectanceCheck", "inspect_reflectance", "with_valid"]
