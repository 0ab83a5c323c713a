"""The geometry experiment (--quick): JSON keys, PNG, and the calibrated model beating the nominal
ones on a held-out scan."""

import json

import pytest

from spectralgrasp.experiments import geometry


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("geo") / "geometry.json"
    return out, geometry.run(out, quick=True)


def test_writes_json_and_png(result):
    path, res = result
    assert path.exists() and path.with_suffix(".png").exists()
    on_disk = json.loads(path.read_text())
    assert on_disk["summary"] == res["summary"]
    for name in ("paper_nominal", "exact_nominal", "calibrated"):
        m = on_disk["models"][name]
        for key in ("rms_error_mm", "rms_error_px", "max_error_px", "n_dots"):
            assert key in m
    assert on_disk["held_out_target"] != on_disk["training_target"]  # evaluated on another placement


def test_calibrated_beats_nominal_on_held_out_dots(result):
    _, res = result
    m = res["models"]
    assert m["calibrated"]["n_dots"] >= 40  # measured 45 (all of the held-out grid)
    assert m["calibrated"]["rms_error_px"] < m["exact_nominal"]["rms_error_px"] / 3
    assert m["calibrated"]["rms_error_px"] < m["paper_nominal"]["rms_error_px"] / 3
    # the acceptance figures (quick camera: 64 px, ~4.9 mm pixels)
    assert m["calibrated"]["rms_error_px"] <= 0.3 and m["calibrated"]["max_error_px"] <= 1.0
    # and a small margin above what the seeded quick run measures: calibrated 0.126 px RMS, 0.275 px
    # max; the nominal models are off by 1.50 (exact) and 1.55 (paper) px RMS on the as-built rig
    assert m["calibrated"]["rms_error_px"] < 0.15 and m["calibrated"]["max_error_px"] < 0.33
    assert m["exact_nominal"]["rms_error_px"] > 1.3 and m["paper_nominal"]["rms_error_px"] > 1.3
    assert res["summary"]["training_rms_residual_px"] > 0  # a real fit, not an exact identity


@pytest.mark.slow
def test_full_size_acceptance(tmp_path):
    """The issue's targets on the full VNIR sensor (0.6 mm grid cells), held-out scan."""
    res = geometry.run(tmp_path / "geometry.json", quick=False)
    cal = res["models"]["calibrated"]
    assert cal["n_dots"] >= 90
    assert cal["rms_error_px"] <= 0.3 and cal["max_error_px"] <= 1.0
    assert cal["rms_error_mm"] <= 0.3 * 0.61
