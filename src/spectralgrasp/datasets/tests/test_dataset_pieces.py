"""Piece sets: mean spectra per piece, made without keeping a cube, read back or refused clearly."""

from __future__ import annotations

import numpy as np
import pytest

from spectralgrasp.datasets.pieces import PieceSet, measure_pieces, read_pieces, simulate_pieces, write_pieces
from spectralgrasp.errors import FieldError

WL = np.linspace(420.0, 980.0, 5)


def test_measure_pieces_averages_each_interior_and_names_its_sample():
    refl = np.full((50, 70, 5), 0.5, np.float32)
    inst = np.full((50, 70), -1, np.int16)
    inst[5:30, 5:30], refl[5:30, 5:30] = 0, 0.1
    inst[10:40, 40:68], refl[10:40, 40:68] = 2, 0.3
    refl[5:30, 5] = 9.0  # the rim of piece 0 is left out
    valid = np.ones((50, 70), bool)
    valid[20:22, 50:52] = False  # invalid pixels are not averaged (here all inside piece 2)
    refl[20:22, 50:52] = 99.0
    rows = measure_pieces(refl, valid, inst, ["linen", "wool", "silk"], ["black", "white", "blue"], ["a", "b", "c"])
    assert rows["fibre"].tolist() == ["linen", "silk"] and rows["dye"].tolist() == ["black", "blue"]
    assert rows["sample_id"].tolist() == ["a", "c"]
    np.testing.assert_allclose(rows["mean_reflectance"], [[0.1] * 5, [0.3] * 5], atol=1e-6)
    assert rows["n_px"][0] == 21 * 21


def _set(n=4):
    return PieceSet(
        np.full((n, WL.size), 0.2),
        np.full(n, 500),
        np.array(["linen"] * n),
        np.array(["black"] * n),
        np.array([f"s{i}" for i in range(n)]),
        WL,
        "test",
    )


def test_piece_set_round_trips_and_bad_files_name_the_field(tmp_path):
    p = tmp_path / "p.npz"
    write_pieces(p, _set())
    back = read_pieces(p)
    assert len(back) == 4 and back.source == "test" and back.sample_id.tolist() == ["s0", "s1", "s2", "s3"]
    np.testing.assert_array_equal(back.mean_reflectance, _set().mean_reflectance)
    assert [f.name for f in tmp_path.iterdir()] == ["p.npz"]  # no temporary left behind
    bad = tmp_path / "bad.npz"
    np.savez(bad, mean_reflectance=np.zeros((2, 5)))
    with pytest.raises(FieldError, match="format"):
        read_pieces(bad)
    s = _set()
    write_pieces(bad, PieceSet(s.mean_reflectance[:, :3], s.n_px, s.fibre, s.dye, s.sample_id, WL, ""))
    with pytest.raises(FieldError, match="mean_reflectance"):
        read_pieces(bad)
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(FieldError, match="cannot be read"):
        read_pieces(tmp_path / "text.npz")


def test_simulated_pieces_are_new_samples_of_every_fibre_and_dye(monkeypatch):
    from spectralgrasp.datasets import make
    from spectralgrasp.perception.tests.conftest import fake_image

    monkeypatch.setattr(
        make, "image_scene", lambda scene, seed, references=None: fake_image(scene, seed, shape=(400, 250))
    )
    p = simulate_pieces(2, seed=5, dyes=("black", "white"))
    assert len(p) == 32  # 16 pieces a scene (discrete: every one whole in view)
    assert set(p.dye.tolist()) == {"black", "white"}
    assert set(p.fibre.tolist()) == {"linen", "wool", "silk", "acetate"}
    assert all(s.startswith(("P5-0-", "P5-1-")) for s in p.sample_id)
    assert np.unique(p.sample_id).size == len(p)
    with pytest.raises(FieldError, match="n_scenes"):
        simulate_pieces(0, seed=5)
    with pytest.raises(FieldError, match="layout"):
        simulate_pieces(1, seed=5, layout="stacked")
    heap = simulate_pieces(1, seed=5, dyes=("black", "white"), layout="cluttered")
    assert 0 < len(heap) <= 16 and "cluttered" in heap.source
