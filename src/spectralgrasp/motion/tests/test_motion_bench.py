"""The `lqt_pick_trajectory` benchmark's entry is consistent (timings themselves are not asserted)."""

import pytest

from spectralgrasp.bench import run_benchmarks


@pytest.mark.slow
def test_lqt_pick_trajectory_entry():
    e = run_benchmarks(["lqt_pick_trajectory"])["lqt_pick_trajectory"]
    assert 0 < e["min_s"] <= e["median_s"] <= e["max_s"] and e["runs"] >= 3
    assert e["samples"] == round(e["horizon_s"] * e["rate_hz"]) + 1
    assert e["meets_target"] == (e["median_s"] <= e["target_s"] == 0.002)
    assert e["ik_per_sample_median_s"] * e["samples"] == pytest.approx(e["ik_all_samples_median_s"])
    assert e["max_waypoint_error_mm"] < 0.01 and e["pick_duration_s"] == pytest.approx(e["horizon_s"])
