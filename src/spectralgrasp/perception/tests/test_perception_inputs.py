"""Cubes that are not plausible reflectance are refused by name; NaN pixels are left out and counted."""

import doctest

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.errors import FieldError
from spectralgrasp.perception import inputs
from spectralgrasp.perception.inputs import inspect_reflectance
from spectralgrasp.perception.types import PixelProbabilities


class _Cube:
    def __init__(self, r, valid=None):
        self.reflectance = np.asarray(r, np.float32)
        self.valid = np.ones(r.shape[:2], bool) if valid is None else valid


def _cloth(h=40, w=50, b=32, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.02, 0.9, (h, w, 1)) * np.ones((1, 1, b)) + rng.normal(0, 0.005, (h, w, b))


def test_the_module_example_runs():
    assert doctest.testmod(inputs, optionflags=doctest.ELLIPSIS).failed == 0


def test_plausible_reflectance_passes_untouched():
    c = _Cube(_cloth())
    check = inspect_reflectance(c)
    assert check.nonfinite_px == 0 and check.valid is c.valid


@pytest.mark.parametrize(
    "damage, words",
    [
        (lambda r: r * 0.0, "dark"),  # a dead lamp, a lens cap
        (lambda r: -r, "below"),  # a sign error
        (lambda r: r * 1000.0, "above 2.05"),  # reflectance in DN or per mille
        (lambda r: r * 100.0, "percent"),
    ],
)
def test_cubes_that_are_not_reflectance_are_refused_by_name(damage, words):
    with pytest.raises(FieldError, match="reflectance") as e:
        inspect_reflectance(_Cube(damage(_cloth())), "scene.h5")
    assert words in str(e.value) and "scene.h5" in str(e.value) and "fix:" in str(e.value)


def test_a_nan_band_refuses_the_cube_and_names_it():
    r = _cloth()
    r[..., 7] = np.nan
    with pytest.raises(FieldError, match="band\\(s\\) 7 "):
        inspect_reflectance(_Cube(r))


def test_nan_pixels_inside_the_valid_mask_are_left_out_and_counted():
    r = _cloth()
    r[10:14, 20:25, :] = np.nan  # a damaged block
    r[30, 3, 0] = np.inf  # one inf in a band the check reads
    check = inspect_reflectance(_Cube(r))
    assert check.nonfinite_px == 4 * 5 + 1 and not check.valid[10:14, 20:25].any() and not check.valid[30, 3]
    assert check.valid.sum() == 40 * 50 - 21
    all_nan = np.full_like(r, np.nan)
    with pytest.raises(FieldError, match="NaN or inf"):
        inspect_reflectance(_Cube(all_nan))


def test_a_classifier_never_turns_a_nan_probability_into_a_class():
    from spectralgrasp.perception.classify import _finite_only

    p = np.full((3, 4, 2), 0.5, np.float32)
    m = np.ones((3, 4), bool)
    p[1, 1] = np.nan
    m2, n = _finite_only(p, m)
    assert n == 1 and not m2[1, 1] and m2.sum() == 11
    probs = PixelProbabilities(p, m2, ("a", "b"), dropped_px=n)
    assert probs.label_image()[1, 1] < 0 or not probs.mask[1, 1]


@settings(max_examples=40, deadline=None)
@given(scale=st.floats(min_value=0.2, max_value=1.5), offset=st.floats(min_value=-0.01, max_value=0.05))
def test_any_plausible_cloth_cube_passes(scale, offset):
    r = np.clip(_cloth(20, 20, 8) * scale + offset, 0.0, 2.0)
    assert inspect_reflectance(_Cube(r)).nonfinite_px == 0
