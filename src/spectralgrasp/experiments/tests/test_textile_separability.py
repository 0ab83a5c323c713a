"""The black-textile separability experiment, quick version, end to end through the simulator."""

from __future__ import annotations

import json

import pytest


def test_quick_run_writes_json_and_png(tmp_path):
    from spectralgrasp.experiments.textile_separability import run

    out = run(tmp_path / "sep.json", quick=True)
    assert json.loads((tmp_path / "sep.json").read_text()) == json.loads(json.dumps(out))
    assert (tmp_path / "sep.png").stat().st_size > 10_000
    s = out["summary"]
    assert set(s) == {"accuracy_noise_free", "accuracy_cube", "accuracy_rgb", "chance"}
    for v in ("noise_free", "cube", "rgb"):
        r = out["results"][v]
        assert r["n_train"] > 1000 and r["n_test"] > 1000
        assert sum(map(sum, r["confusion"])) == r["n_test"]
    # split by physical sample: training and test scenes hold disjoint samples
    assert {sc["split"] for sc in out["scenes"]} == {"train", "test"}
    assert set(out["samples"].values()) == {"train", "test"}
    # end-to-end sanity: if labels and cube pixels were misregistered, the cube view would sit at chance
    assert s["accuracy_noise_free"] > s["chance"] + 0.2
    assert s["accuracy_cube"] > s["chance"] + 0.2
