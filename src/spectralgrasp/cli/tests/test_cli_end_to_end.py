"""The command line end to end on the quick (small-sensor) simulated PRISM."""

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from spectralgrasp.cli.main import app
from spectralgrasp.cube.calibration import load_calibration
from spectralgrasp.cube.cubefile import read_cube
from spectralgrasp.cube.dots import parse_target
from spectralgrasp.cube.scanfile import read_scan
from spectralgrasp.experiments.geometry import error_figures, locate_dots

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


def test_reconstruct_with_the_calibration_puts_held_out_dots_where_they_are(tmp_path):
    """`reconstruct --calibration` really uses the fitted model: on a second scan of the grid (other
    noise), the dots of the calibrated cube lie at the target's known positions, several times
    closer than in the cube made with the nominal geometry written in the scan (the simulated rig
    is as-built, off its nominal geometry). Measured (quick camera): 0.17 px RMS vs 1.46 px."""
    train, test, cal, nominal, calibrated = (tmp_path / n for n in ("a.h5", "b.h5", "cal.json", "n.h5", "c.h5"))
    _ok(["scan", "--sim", "--target", "dot-grid", "--quick", "--seed", "0", "-o", train])
    _ok(["scan", "--sim", "--target", "dot-grid", "--quick", "--seed", "1", "-o", test])
    _ok(["calibrate", "geometry", train, "-o", cal])
    _ok(["reconstruct", test, "-o", nominal])
    _ok(["reconstruct", test, "-o", calibrated, "--calibration", cal])
    target = parse_target(read_scan(test).target)
    err = {}
    for name, path in (("nominal", nominal), ("calibrated", calibrated)):
        cube = read_cube(path)
        err[name] = error_figures(*locate_dots(cube, target), cube.pixel_mm)
        assert err[name]["n_dots"] >= 80, (name, err[name]["n_dots"])  # 117 dots, most in the swath
    assert err["calibrated"]["rms_error_px"] < 0.25 and err["calibrated"]["max_error_px"] < 0.5
    assert err["calibrated"]["rms_error_px"] < err["nominal"]["rms_error_px"] / 4
    c = read_cube(calibrated)
    assert c.attrs["calibration"] == str(cal)
    assert c.attrs["geometry"] == load_calibration(cal).geometry.to_dict()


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
    # what `perceive` writes, for the demo's first scan: every piece seen, each with its pose
    objects = json.loads((tmp_path / "demo" / "objects.json").read_text())
    assert objects["format"] == "spectralgrasp.objects" and len(objects["objects"]) >= 1
    assert all(len(o["centroid_mm"]) == 2 for o in objects["objects"])
    assert (tmp_path / "demo" / "perception.png").exists() and "objects.json" in out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["geometry", "resolution"])
def test_experiments_quick(tmp_path, name):
    js = tmp_path / f"{name}.json"
    _ok(["experiment", name, "--quick", "--json", js])
    assert js.exists() and js.with_suffix(".png").exists()
    json.loads(js.read_text())


# --- the CLI's plain helpers (mutation testing reaches these; the typer commands it skips) --------


def test_bands_option_parses_start_stop_and_all():
    import typer

    from spectralgrasp.cli.main import _parse_bands

    assert _parse_bands(None) is None and _parse_bands("all") is None
    assert _parse_bands("49:399") == slice(49, 399)
    assert _parse_bands(":10") == slice(None, 10) and _parse_bands("5:") == slice(5, None)
    for bad in ("a-b", "1:2:3", "x:4"):
        with pytest.raises(typer.BadParameter, match=f"--bands must look like START:STOP.*{bad!r}"):
            _parse_bands(bad)


def test_projection_model_is_the_calibration_or_the_named_model_on_the_scan_geometry(tmp_path):
    from spectralgrasp.cli.main import _projection_model
    from spectralgrasp.cube.geometry import ExactModel, PaperModel, PrismGeometry

    class _Raw:
        geometry = PrismGeometry(width_px=64, rows=120)

    assert isinstance(_projection_model(_Raw, None, "paper"), PaperModel)
    m = _projection_model(_Raw, None, "exact")
    assert isinstance(m, ExactModel) and m.geometry == _Raw.geometry
    with pytest.raises(ValueError, match="unknown projection model"):
        _projection_model(_Raw, None, "pinhole")
    _ok(["scan", "--sim", "--target", "dot-grid", "--quick", "-o", tmp_path / "t.h5"])
    _ok(["calibrate", "geometry", tmp_path / "t.h5", "-o", tmp_path / "cal.json"])
    m = _projection_model(_Raw, tmp_path / "cal.json", "paper")  # the calibration wins over --model
    assert isinstance(m, ExactModel) and m.geometry == load_calibration(tmp_path / "cal.json").geometry
    assert m.geometry != _Raw.geometry


def test_calibrate_with_a_bad_target_file_names_it(tmp_path):
    _ok(["scan", "--sim", "--target", "dot-grid", "--quick", "-o", tmp_path / "t.h5"])
    res = runner.invoke(
        app,
        [
            "calibrate",
            "geometry",
            str(tmp_path / "t.h5"),
            "-o",
            str(tmp_path / "c.json"),
            "--target",
            str(tmp_path / "none.json"),
        ],
    )
    assert res.exit_code == 2 and "none.json: cannot read the target file" in " ".join(res.output.split())
    (tmp_path / "bad.json").write_text("{rows: 3")
    res = runner.invoke(
        app,
        [
            "calibrate",
            "geometry",
            str(tmp_path / "t.h5"),
            "-o",
            str(tmp_path / "c.json"),
            "--target",
            str(tmp_path / "bad.json"),
        ],
    )
    text = " ".join(res.output.split())  # the console wraps long lines
    assert res.exit_code == 2 and "field 'target': not valid JSON" in text and '"kind": "dot_grid"' in text
    assert not (tmp_path / "c.json").exists()


def test_experiment_prints_the_summary_and_what_it_wrote(tmp_path, monkeypatch):
    import sys
    import types

    from spectralgrasp.errors import SpectralGraspError

    calls = []

    def run(path, quick):
        calls.append((path, quick))
        if quick:
            raise SpectralGraspError("no quick version")
        return {"summary": {"figure": 1.5}, "detail": [1, 2, 3]}

    monkeypatch.setitem(sys.modules, "spectralgrasp.experiments.resolution", types.SimpleNamespace(run=run))
    out = _ok(["experiment", "resolution", "--json", tmp_path / "r.json"])
    assert calls == [(tmp_path / "r.json", False)]
    assert json.loads(out[: out.index("}") + 1]) == {"figure": 1.5} and "detail" not in out
    assert f"wrote {tmp_path / 'r.json'} and {tmp_path / 'r.png'}" in out
    res = runner.invoke(app, ["experiment", "resolution", "--quick", "--json", str(tmp_path / "r.json")])
    assert res.exit_code == 2 and "no quick version" in " ".join(res.output.split())
    # no summary: the whole result, and values JSON cannot hold as text
    monkeypatch.setitem(
        sys.modules,
        "spectralgrasp.experiments.resolution",
        types.SimpleNamespace(run=lambda path, quick: {"figure": 2.5, "file": tmp_path}),
    )
    out = _ok(["experiment", "resolution", "--json", tmp_path / "r.json"])
    assert json.loads(out[: out.index("}") + 1]) == {"figure": 2.5, "file": str(tmp_path)}
