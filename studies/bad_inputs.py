"""Does every command after the cube refuse bad input cleanly? A fresh set of bad inputs, run as a user would.

    uv run --frozen python studies/bad_inputs.py [--json out/bad_inputs.json] [--timeout 120]

Each case runs `spectralgrasp ...` in its own process, with a timeout, from a scratch folder of
inputs made here (a quick simulated cube and scan, the shipped quick model, points, waypoints, a run
record), then damaged one way. An outcome is one of:

* refused: exit status 2 and an `error:` line, no traceback (the house rule: a typed error naming the
  field and the fix);
* accepted: exit 0 (right for the cases marked `ok`; for the others a silent acceptance);
* crashed: a Python traceback; hung: still running at the timeout.

The cases are new, not issue 23's 223 (those were not kept): the same surfaces (perceive, classify,
trajectory, calibrate robot, replay, train), damaged in the ways real files and users damage them.
Backs the issue 23 note (the acceptance's "fresh set of bad inputs").
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from spectralgrasp.cube.cubefile import read_cube, write_cube
from spectralgrasp.perception.modeldir import default_model_dir

EXE = str(Path(sys.executable).with_name("spectralgrasp"))


def _sg(*args: str, cwd: Path, timeout: float) -> tuple[str, int | None, str]:
    t0 = time.perf_counter()
    try:
        p = subprocess.run([EXE, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "hung", None, f"still running after {timeout:.0f} s"
    out = p.stdout + p.stderr
    if "Traceback (most recent call last)" in out:
        kind = "crashed"
    elif p.returncode == 0:
        kind = "accepted"
    elif p.returncode == 2 and "error:" in out:
        kind = "refused"
    else:
        kind = f"exit {p.returncode}"
    last = [line for line in out.strip().splitlines() if line.strip()]
    return kind, p.returncode, (" ".join(last[-3:]) if last else "")[:300] + f" [{time.perf_counter() - t0:.1f} s]"


def _inputs(d: Path, timeout: float) -> dict[str, Path]:
    """The good inputs everything is damaged from."""
    _sg("scan", "--sim", "--quick", "--target", "textiles", "-o", str(d / "scan.h5"), cwd=d, timeout=timeout)
    _sg("reconstruct", str(d / "scan.h5"), "-o", str(d / "cube.h5"), cwd=d, timeout=timeout)
    shutil.copytree(default_model_dir(24), d / "model")
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-140, 140, 8), rng.uniform(-230, 240, 8), rng.uniform(0, 20, 8)])
    Q = P @ np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]).T + [-280.0, 0, 0] + rng.normal(0, 0.2, P.shape)
    (d / "points.json").write_text(json.dumps({"table_mm": P.tolist(), "robot_mm": Q.tolist()}))
    (d / "waypoints.json").write_text(json.dumps({"waypoints_mm": [[300, 0, 150], [350, 50, 40]]}))
    return {"cube": d / "cube.h5", "scan": d / "scan.h5", "model": d / "model"}


def _cube_variant(d: Path, name: str, f) -> Path:
    c = read_cube(d / "cube.h5")
    f(c)
    out = d / f"{name}.h5"
    write_cube(out, c)
    return out


def _cases(d: Path) -> list[tuple[str, bool, list[str]]]:
    """(name, should be accepted, argv)."""
    cube, model = str(d / "cube.h5"), str(d / "model")

    def nan_band(c):
        c.reflectance[..., 3] = np.nan

    def nan_block(c):
        c.reflectance[10:30, 10:40, :] = np.nan

    def scale(k):
        def f(c):
            c.reflectance *= k

        return f

    def zero(c):
        c.reflectance[...] = 0.0

    v = {
        "nan_band": _cube_variant(d, "nan_band", nan_band),
        "nan_block": _cube_variant(d, "nan_block", nan_block),
        "x100": _cube_variant(d, "x100", scale(100.0)),
        "negated": _cube_variant(d, "negated", scale(-1.0)),
        "zero": _cube_variant(d, "zero", zero),
        "half": _cube_variant(d, "half", scale(0.5)),
    }
    truncated = d / "truncated.h5"
    truncated.write_bytes((d / "cube.h5").read_bytes()[:5000])
    text_mat = d / "cube.mat"
    text_mat.write_text("not matlab\n")
    bad_model = d / "bad_model"
    shutil.copytree(model, bad_model)
    w = (bad_model / "weights.pt").read_bytes()
    (bad_model / "weights.pt").write_bytes(w[: len(w) // 3])
    swapped = d / "swapped_model"
    shutil.copytree(model, swapped)
    shutil.copy(default_model_dir(None) / "mnf.npz", swapped / "mnf.npz")
    pts = json.loads((d / "points.json").read_text())
    metres = d / "points_m.json"
    metres.write_text(
        json.dumps({"table_mm": pts["table_mm"], "robot_mm": (np.array(pts["robot_mm"]) / 1000).tolist()})
    )
    mirrored = d / "points_mirror.json"
    q = np.array(pts["robot_mm"])
    q[:, 0] = -q[:, 0]
    mirrored.write_text(json.dumps({"table_mm": pts["table_mm"], "robot_mm": q.tolist()}))
    outlier = d / "points_outlier.json"
    q = np.array(pts["robot_mm"])
    q[2] += [80.0, 0, 0]
    outlier.write_text(json.dumps({"table_mm": pts["table_mm"], "robot_mm": q.tolist()}))
    short = d / "points_short.json"
    short.write_text(json.dumps({"table_mm": pts["table_mm"][:2], "robot_mm": pts["robot_mm"][:2]}))
    strings = d / "points_str.json"
    strings.write_text(json.dumps({"table_mm": [["a", "b", "c"]] * 4, "robot_mm": [[1, 2, 3]] * 4}))
    wp = str(d / "waypoints.json")
    many = d / "waypoints_many.json"
    many.write_text(json.dumps({"waypoints_mm": [[300, 0, 150]] * 50_000}))
    nanwp = d / "waypoints_nan.json"
    nanwp.write_text('{"waypoints_mm": [[300, 0, NaN], [350, 50, 40]]}')
    not_json = d / "not.json"
    not_json.write_text("{oops")
    empty = d / "empty.mcap"
    empty.write_bytes(b"")
    junk = d / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    o = str(d / "out")
    return [
        ("perceive: the good cube", True, ["perceive", cube, "--model", model, "-o", o + "/p.json"]),
        (
            "perceive: half as bright (plausible)",
            True,
            ["perceive", str(v["half"]), "--model", model, "-o", o + "/p.json"],
        ),
        ("perceive: a NaN band", False, ["perceive", str(v["nan_band"]), "--model", model, "-o", o + "/p.json"]),
        (
            "perceive: a NaN block (left out, counted)",
            True,
            ["perceive", str(v["nan_block"]), "--model", model, "-o", o + "/p.json"],
        ),
        ("perceive: x100", False, ["perceive", str(v["x100"]), "--model", model, "-o", o + "/p.json"]),
        ("perceive: negated", False, ["perceive", str(v["negated"]), "--model", model, "-o", o + "/p.json"]),
        ("perceive: all zero", False, ["perceive", str(v["zero"]), "--model", model, "-o", o + "/p.json"]),
        ("perceive: a truncated cube file", False, ["perceive", str(truncated), "--model", model, "-o", o + "/p.json"]),
        (
            "perceive: a raw scan for a cube",
            False,
            ["perceive", str(d / "scan.h5"), "--model", model, "-o", o + "/p.json"],
        ),
        ("perceive: truncated weights", False, ["perceive", cube, "--model", str(bad_model), "-o", o + "/p.json"]),
        (
            "perceive: an MNF from another model",
            False,
            ["perceive", cube, "--model", str(swapped), "-o", o + "/p.json"],
        ),
        ("perceive: no such model", False, ["perceive", cube, "--model", str(d / "nope"), "-o", o + "/p.json"]),
        ("perceive: output through a file", False, ["perceive", cube, "--model", model, "-o", cube + "/p.json"]),
        (
            "perceive: cup diameter 0",
            False,
            ["perceive", cube, "--model", model, "-o", o + "/p.json", "--cup-diameter-mm", "0"],
        ),
        (
            "perceive: cup diameter nan",
            False,
            ["perceive", cube, "--model", model, "-o", o + "/p.json", "--cup-diameter-mm", "nan"],
        ),
        (
            "perceive: min confidence 2",
            False,
            ["perceive", cube, "--model", model, "-o", o + "/p.json", "--min-confidence", "2"],
        ),
        ("classify: the good cube", True, ["classify", cube, "--model", model, "-o", o + "/l.h5"]),
        ("classify: a NaN band", False, ["classify", str(v["nan_band"]), "--model", model, "-o", o + "/l.h5"]),
        ("classify: x100", False, ["classify", str(v["x100"]), "--model", model, "-o", o + "/l.h5"]),
        ("classify: all zero", False, ["classify", str(v["zero"]), "--model", model, "-o", o + "/l.h5"]),
        ("classify: a text file named .mat", False, ["classify", str(text_mat), "--model", model, "-o", o + "/l.h5"]),
        ("classify: truncated weights", False, ["classify", cube, "--model", str(bad_model), "-o", o + "/l.h5"]),
        (
            "classify: unknown runtime",
            False,
            ["classify", cube, "--model", model, "-o", o + "/l.h5", "--runtime", "tpu"],
        ),
        ("trajectory: good", True, ["trajectory", wp, "-o", o + "/t.json"]),
        ("trajectory: speed 0", False, ["trajectory", wp, "-o", o + "/t.json", "--max-speed-mm-s", "0"]),
        ("trajectory: accel -1", False, ["trajectory", wp, "-o", o + "/t.json", "--max-accel-mm-s2", "-1"]),
        ("trajectory: jerk nan", False, ["trajectory", wp, "-o", o + "/t.json", "--max-jerk-mm-s3", "nan"]),
        ("trajectory: yaw inf", False, ["trajectory", wp, "-o", o + "/t.json", "--yaw-deg", "inf"]),
        ("trajectory: tool length 0", False, ["trajectory", wp, "-o", o + "/t.json", "--tool-length-mm", "0"]),
        ("trajectory: 50 000 waypoints", False, ["trajectory", str(many), "-o", o + "/t.json"]),
        ("trajectory: a NaN waypoint", False, ["trajectory", str(nanwp), "-o", o + "/t.json"]),
        ("trajectory: not JSON", False, ["trajectory", str(not_json), "-o", o + "/t.json"]),
        ("trajectory: output through a file", False, ["trajectory", wp, "-o", wp + "/t.json"]),
        ("calibrate robot: good", True, ["calibrate", "robot", str(d / "points.json"), "-o", o + "/r.json"]),
        (
            "calibrate robot: one outlier (dropped, named)",
            True,
            ["calibrate", "robot", str(outlier), "-o", o + "/r.json"],
        ),
        ("calibrate robot: metres", False, ["calibrate", "robot", str(metres), "-o", o + "/r.json"]),
        ("calibrate robot: mirrored", False, ["calibrate", "robot", str(mirrored), "-o", o + "/r.json"]),
        ("calibrate robot: two pairs", False, ["calibrate", "robot", str(short), "-o", o + "/r.json"]),
        ("calibrate robot: strings", False, ["calibrate", "robot", str(strings), "-o", o + "/r.json"]),
        (
            "calibrate robot: tolerance -1",
            False,
            ["calibrate", "robot", str(d / "points.json"), "-o", o + "/r.json", "--max-rms-mm", "-1"],
        ),
        ("replay: an empty file", False, ["replay", str(empty), "-o", o + "/rep"]),
        ("replay: magic then zeros", False, ["replay", str(junk), "-o", o + "/rep"]),
        ("replay: a cube for a record", False, ["replay", cube, "-o", o + "/rep"]),
        ("replay: no such file", False, ["replay", str(d / "none.mcap"), "-o", o + "/rep"]),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args()
    d = Path(tempfile.mkdtemp(prefix="bad_inputs_"))
    _inputs(d, a.timeout)
    rows = []
    for name, ok, argv in _cases(d):
        kind, rc, tail = _sg(*argv, cwd=d, timeout=a.timeout)
        verdict = "right" if (kind == "accepted") == ok and kind in ("accepted", "refused") else "WRONG"
        rows.append(
            {"case": name, "should": "accept" if ok else "refuse", "outcome": kind, "verdict": verdict, "tail": tail}
        )
        print(f"{verdict:5s} {kind:9s} {name}: {tail[:160]}", flush=True)
    counts = {k: sum(r["outcome"] == k for r in rows) for k in sorted({r["outcome"] for r in rows})}
    summary = {"cases": len(rows), "outcomes": counts, "wrong": [r["case"] for r in rows if r["verdict"] == "WRONG"]}
    print(json.dumps(summary, indent=2))
    if a.json:
        from spectralgrasp.provenance import machine_info
        from spectralgrasp.util_io import write_json

        write_json(a.json, {"summary": summary, "cases": rows, "machine": machine_info()})
    shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main()
