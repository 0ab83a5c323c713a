"""Splits: by physical sample, stratified fraction, fixed N per class, spatial blocks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.datasets.splits import (
    fixed_per_class,
    sample_pixel_masks,
    spatial_blocks,
    split_items,
    split_samples,
    stratified_fraction,
)
from spectralgrasp.errors import FieldError


def _pool(n_classes=5, per_class=11):
    ids = [f"c{c}-{k}" for c in range(n_classes) for k in range(per_class)]
    return ids, [int(i.split("-")[0][1:]) for i in ids]


def test_split_by_sample_is_disjoint_stratified_and_seeded():
    ids, cls = _pool()
    s = split_samples(ids, cls, (6, 2, 3), seed=1)
    assert set(s) == set(ids) and set(s.values()) == {"train", "validation", "test"}
    train = {k for k, v in s.items() if v == "train"}
    test = {k for k, v in s.items() if v == "test"}
    assert not train & test
    for c in range(5):
        got = [s[i] for i, k in zip(ids, cls) if k == c]
        assert (got.count("train"), got.count("validation"), got.count("test")) == (6, 2, 3)
    assert split_samples(ids, cls, (6, 2, 3), seed=1) == s
    assert split_samples(ids, cls, (6, 2, 3), seed=2) != s


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=1, max_size=60), st.integers(0, 10**6))
def test_split_by_sample_every_sample_once(classes, seed):
    ids = [f"s{i}" for i in range(len(classes))]
    s = split_samples(ids, classes, (0.6, 0.2, 0.2), seed=seed)
    assert list(s) == ids
    for c in set(classes):
        got = [s[i] for i, k in zip(ids, classes) if k == c]
        if len(got) >= 2:
            assert "train" in got and "test" in got  # every class is trained and tested


def test_split_errors():
    with pytest.raises(FieldError, match="sample_ids"):
        split_samples(["a", "a"], [0, 0])
    with pytest.raises(FieldError, match="class_ids"):
        split_samples(["a", "b"], [0])
    with pytest.raises(FieldError, match="fractions"):
        split_samples(["a"], [0], (1.0, -1.0, 0.5))


def test_split_items_and_pixel_masks():
    names = split_items(10, (0.6, 0.2, 0.2), seed=0)
    assert sorted(names).count("train") == 6 and names.count("test") == 2
    inst = np.array([[-1, 0, 1], [1, 2, 2]])
    m = sample_pixel_masks(inst, ("a", "b", "c"), {"a": "train", "b": "test", "c": "train"})
    np.testing.assert_array_equal(m["train"], [[False, True, False], [False, True, True]])
    np.testing.assert_array_equal(m["test"], [[False, False, True], [True, False, False]])
    assert not m["validation"].any()
    with pytest.raises(FieldError, match="sample_split"):
        sample_pixel_masks(inst, ("a", "b", "c"), {"a": "train"})


def _label_map(seed=0, shape=(60, 80), n_classes=6):
    rng = np.random.default_rng(seed)
    y = rng.integers(0, n_classes + 1, shape)  # 0 = unlabelled
    y[:5] = 0
    return y


def test_stratified_fraction():
    y = _label_map()
    s = stratified_fraction(y, 0.1, seed=3)
    assert not (s["train"] & s["test"]).any()
    np.testing.assert_array_equal(s["train"] | s["test"], y > 0)
    for c in range(1, 7):
        n = (y == c).sum()
        assert s["train"][y == c].sum() == round(0.1 * n)
    assert np.array_equal(stratified_fraction(y, 0.1, seed=3)["train"], s["train"])
    assert not np.array_equal(stratified_fraction(y, 0.1, seed=4)["train"], s["train"])


def test_fixed_per_class():
    y = _label_map()
    y[y == 6] = 0
    y[10, 10] = 6  # a class with a single pixel: it goes to training (half, rounded up)
    s = fixed_per_class(y, 20, seed=0)
    for c in range(1, 6):
        assert s["train"][y == c].sum() == 20
    assert s["train"][y == 6].sum() == 1
    assert not (s["train"] & s["test"]).any()
    with pytest.raises(FieldError, match="n_per_class"):
        fixed_per_class(y, 0)


@pytest.mark.parametrize("buffer_px", [0, 3])
def test_spatial_blocks_are_disjoint(buffer_px):
    y = _label_map(shape=(90, 70))
    s = spatial_blocks(y, 15, 0.5, seed=2, buffer_px=buffer_px)
    tr, te = s["train"], s["test"]
    assert tr.any() and te.any() and not (tr & te).any()
    blocks = (np.arange(90)[:, None] // 15) * 5 + np.arange(70)[None, :] // 15
    assert not set(blocks[tr]) & set(blocks[te])
    frac = tr.sum() / (y > 0).sum()
    assert 0.4 < frac < 0.75
    if buffer_px:
        ti, tj = np.nonzero(tr)
        for i, j in zip(*np.nonzero(te)):
            assert np.min(np.maximum(np.abs(ti - i), np.abs(tj - j))) > buffer_px
