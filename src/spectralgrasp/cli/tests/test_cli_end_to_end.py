"""The command line end to end on the quick (small-sensor) simulated PRISM."""

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from spectralgrasp.cli.main import app

runner = CliRunner()


def _ok(args):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output + (repr(res.exception) if res.exception else "")
    return res.output


def test_help_lists_the_commands():
    out = _ok(["--help"])
    for cmd in ("demo", "scan", "reconstruct", "calibrate", "experiment", "bench", "dataset", "pictures"):
        assert cmd in out


def test_scan_reconstruct_calibrate_round_trip(tmp_path):
    scan, cube, cal, cube_cal, png = (tmp_path / n for n in ("t.h5", "c.h5", "cal.json", "cc.h5", "c.png"))
    _ok(["scan", "--sim", "--target", "dot-grid", "--quick", "-o", scan])
    with h5py.File(scan) as h5:
        assert h5["frames"].dtype == np.uint16 and "target" in h5.attrs
    _ok(["reconstruct", scan, "-o", cube, "--png", png])
    assert png.stat().st_size > 0
    _ok(["calibrate", "geometry", scan, "-o", cal])
    doc = json.loads(cal.read_text())
    assert "geometry" in doc
    _ok(["reconstruct", scan, "-o", cube_cal, "--calibration", cal])
    with h5py.File(cube_cal) as h5:
        assert h5["reflectance"].dtype == np.float32
        assert h5["reflectance"].shape[:2] == h5["valid"].shape
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no leftover temporaries


def test_reconstruct_bad_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "empty.h5"
    bad.write_bytes(b"")
    res = runner.invoke(app, ["reconstruct", str(bad), "-o", str(tmp_path / "c.h5")])
    assert res.exit_code == 2
    assert "empty" in res.output
    assert not (tmp_path / "c.h5").exists()


def test_reconstruct_bad_bands_option(tmp_path):
    res = runner.invoke(app, ["reconstruct", str(tmp_path / "x.h5"), "-o", str(tmp_path / "c.h5"), "--bands", "a-b"])
    assert res.exit_code != 0 and "--bands" in res.output


def test_bench_unknown_name_is_refused():
    res = runner.invoke(app, ["bench", "--only", "no_such_bench"])
    assert res.exit_code == 2 and "no_such_bench" in res.output


@pytest.mark.slow
def test_demo_quick_writes_what_it_says(tmp_path):
    out = _ok(["demo", "--quick", "--out", tmp_path / "demo"])
    for name in ("scan.h5", "cube.h5", "pseudo_rgb.png", "summary.json"):
        assert (tmp_path / "demo" / name).exists()
        assert name in out
    summary = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert summary["valid_fraction"] > 0.9


@pytest.mark.slow
@pytest.mark.parametrize("name", ["geometry", "resolution"])
def test_experiments_quick(tmp_path, name):
    js = tmp_path / f"{name}.json"
    _ok(["experiment", name, "--quick", "--json", js])
    assert js.exists() and js.with_suffix(".png").exists()
    json.loads(js.read_text())
