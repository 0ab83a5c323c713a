"""The black-textile separability experiment, quick version, end to end through the simulator."""

from __future__ import annotations

import json


def test_quick_run_writes_json_and_png(tmp_path):
    from spectralgrasp.experiments.textile_separability import run

    out = run(tmp_path / "sep.json", quick=True)
    assert json.loads((tmp_path / "sep.json").read_text()) == json.loads(json.dumps(out.to_json()))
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
    # The findings, a small margin below what the seeded quick run measures (noise-free 0.875, cube
    # 0.871, RGB 0.285, chance 0.25): the four blacks separate in VNIR (not perfectly: their NIR
    # edges overlap within a class, docs/materials.md), the cube keeps almost all of that (a
    # misregistration of labels and pixels would drop it towards chance), and an RGB camera cannot
    # tell the blacks apart (near chance).
    assert s["chance"] == 0.25
    assert s["accuracy_noise_free"] > 0.85
    assert s["accuracy_cube"] > 0.84
    assert s["accuracy_noise_free"] - s["accuracy_cube"] < 0.03  # sensor noise and texture cost little
    assert abs(s["accuracy_rgb"] - s["chance"]) < 0.08, "RGB on black textiles should be near chance"
