"""`spectralgrasp bench` writes one JSON: machine once, per benchmark the statistics,
the size of the work and the ratios the issues ask for. Timings are not asserted (benchmarks,
not timed tests); their consistency is."""

import json

import pytest
from typer.testing import CliRunner

from spectralgrasp.cli.main import app


def _bench(tmp_path, *names):
    out = tmp_path / "bench.json"
    args = ["bench", "--json", str(out)]
    for n in names:
        args += ["--only", n]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert set(doc) == {"machine", *names}
    assert doc["machine"]["cores"] >= 1 and "numpy" in doc["machine"]["versions"]
    for n in names:
        e = doc[n]
        assert e["runs"] >= 3 and 0 < e["min_s"] <= e["median_s"] <= e["max_s"]
    return doc


@pytest.mark.slow
def test_reconstruction_benchmarks_json(tmp_path):
    doc = _bench(tmp_path, "reconstruct_full_scan", "reconstruct_streaming")
    full = doc["reconstruct_full_scan"]
    assert full["bytes"] == 871 * 512 * 350 * 4 and full["pixels"] == 871 * 512
    assert full["ratio_to_numpy_copy"] == pytest.approx(full["median_s"] / full["numpy_copy_median_s"])
    st = doc["reconstruct_streaming"]
    assert st["lines_per_s"] == pytest.approx(1.0 / st["median_s"], rel=1e-6)
    assert st["ratio_to_line_rate"] == pytest.approx(st["lines_per_s"] / st["camera_line_rate_hz"])
    assert st["finalize_median_s"] > 0


@pytest.mark.slow
def test_scene_benchmark_json(tmp_path):
    e = _bench(tmp_path, "scene_generate")["scene_generate"]
    assert e["pixels"] == 871 * 512 and e["frames"] > 871
    parts = e["breakdown_median_s"]
    assert set(parts) == {"scene_s", "simulate_scan_s", "reconstruct_s", "ground_truth_s"}
    assert e["meets_target"] == (e["median_s"] <= e["target_s"])
