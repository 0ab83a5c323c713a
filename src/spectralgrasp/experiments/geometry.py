"""Experiment 2 (docs/reference-data.md): geometric accuracy of the corrected cube, nominal vs calibrated model.

`spectralgrasp experiment geometry --json out/geometry.json [--quick]`

1. Scan a dot grid with the simulated PRISM (an as-built rig with assembly errors, the nominal
   geometry written into the file) and calibrate on that scan (`calibrate_geometry`).
2. Scan the grid again, placed at another offset and with other noise: the held-out scan, so the
   calibrated figure is not a training residual (the training residual is reported as well).
3. Reconstruct the held-out scan on one common metric grid with (a) the paper's formulas with
   the nominal geometry, (b) the ExactModel with the nominal geometry, (c) the calibrated model;
   find the dots in each corrected cube and compare them with their known positions.

Figures per model: rms_error_mm, rms_error_px, max_error_px (px: the error in units of the grid's
pixel size along each axis), mean_error_mm (the bias), n_dots. Target (issue): calibrated RMS
<= 0.3 px and max <= 1 px. The PNG beside the JSON shows the error vectors over the table.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from spectralgrasp.cube.calibration import calibrate_geometry, detection_bands
from spectralgrasp.cube.cubefile import Cube
from spectralgrasp.cube.dots import DotGridTarget, band_mean, detect_dots, parse_target
from spectralgrasp.cube.geometry import ExactModel, PaperModel, default_grid
from spectralgrasp.cube.reconstruct import reconstruct
from spectralgrasp.experiments.result import ExperimentResult
from spectralgrasp.util_io import atomic_path, write_json

TARGET_RMS_PX = 0.3  # the acceptance figures
TARGET_MAX_PX = 1.0


def _targets(quick: bool):
    """(training, held-out) dot grids. Full: sim.targets' "dot-grid" (13 x 9 dots, 35 mm pitch,
    12 mm dots) and the same grid moved by half a pitch in x and -12.5 mm in y. Quick: the QUICK
    camera's pixels are ~4.9 mm, so the dots are 24 mm on a 50 mm pitch."""
    from spectralgrasp.sim.targets import DotGrid, make_target

    if quick:
        return (
            DotGrid(rows=9, cols=6, pitch_mm=50.0, dot_diameter_mm=24.0, center_mm=(0.0, 5.0)),
            DotGrid(rows=9, cols=5, pitch_mm=50.0, dot_diameter_mm=24.0, center_mm=(25.0, -20.0)),
        )
    return make_target("dot-grid"), DotGrid(
        rows=13, cols=8, pitch_mm=35.0, dot_diameter_mm=12.0, center_mm=(17.5, -12.5)
    )


def locate_dots(cube: Cube, target: DotGridTarget) -> tuple[np.ndarray, np.ndarray]:
    """Dots found in a corrected cube, matched to the grid: (found_xy_mm, known_xy_mm), (n, 2).

    A dot is matched to its nearest grid node if within 0.4 pitch and no other dot claims it.
    """
    dy, dx = cube.pixel_mm
    area = np.pi * (target.dot_diameter_mm / 2) ** 2 / (dx * dy)
    dots = detect_dots(band_mean(cube.reflectance), min_area_px=0.3 * area, max_area_px=3.0 * area + 9)
    x = np.interp(dots.col, np.arange(cube.x_mm.size), cube.x_mm)
    y = np.interp(dots.row, np.arange(cube.y_mm.size), cube.y_mm)
    node, dist = target.nearest_dot(x, y)
    ok = (node >= 0) & (dist <= 0.4 * target.pitch_mm)
    counts = np.bincount(node[ok], minlength=target.rows * target.cols)
    ok &= np.where(node >= 0, counts[np.maximum(node, 0)] == 1, False)
    return np.column_stack([x[ok], y[ok]]), target.positions_mm()[node[ok]]


def error_figures(found: np.ndarray, known: np.ndarray, pixel_mm: tuple[float, float]) -> dict:
    dy, dx = pixel_mm
    e = found - known
    if e.shape[0] == 0:
        return {"n_dots": 0, "rms_error_mm": None, "rms_error_px": None, "max_error_px": None}
    e_mm = np.hypot(e[:, 0], e[:, 1])
    e_px = np.hypot(e[:, 0] / dx, e[:, 1] / dy)
    return {
        "n_dots": int(e.shape[0]),
        "rms_error_mm": float(np.sqrt(np.mean(e_mm**2))),
        "rms_error_px": float(np.sqrt(np.mean(e_px**2))),
        "max_error_px": float(e_px.max()),
        "max_error_mm": float(e_mm.max()),
        "median_error_px": float(np.median(e_px)),
        "mean_error_mm": [float(v) for v in e.mean(axis=0)],
        "rms_error_x_mm": float(np.sqrt(np.mean(e[:, 0] ** 2))),
        "rms_error_y_mm": float(np.sqrt(np.mean(e[:, 1] ** 2))),
    }


def run(json_path: Path, quick: bool = False, seed: int = 0) -> ExperimentResult:
    from spectralgrasp.devices.sim_prism import simulate_scan

    t0 = time.perf_counter()
    json_path = Path(json_path)
    train_scene, test_scene = _targets(quick)
    train = simulate_scan(train_scene, seed=seed, quick=quick)
    test = simulate_scan(test_scene, seed=seed + 1, quick=quick)
    cal = calibrate_geometry(train)
    nominal = test.geometry
    models = {"paper_nominal": PaperModel(nominal), "exact_nominal": ExactModel(nominal), "calibrated": cal.model()}
    # One grid for all three, so a pixel means the same in every row of the table.
    grid = default_grid(ExactModel(nominal))
    bands = detection_bands(test.wavelength_nm, 24)
    target = parse_target(test.target)
    per_model, vectors = {}, {}
    for name, model in models.items():
        cube = reconstruct(test, model=model, grid=grid, bands=bands)
        found, known = locate_dots(cube, target)
        per_model[name] = error_figures(found, known, grid.pixel_mm)
        vectors[name] = (known, found - known)
    c = per_model["calibrated"]
    ok = c["n_dots"] > 0 and c["rms_error_px"] <= TARGET_RMS_PX and c["max_error_px"] <= TARGET_MAX_PX
    summary = {
        "held_out_calibrated_rms_error_px": c["rms_error_px"],
        "held_out_calibrated_max_error_px": c["max_error_px"],
        "held_out_calibrated_rms_error_mm": c["rms_error_mm"],
        "held_out_exact_nominal_rms_error_px": per_model["exact_nominal"]["rms_error_px"],
        "held_out_paper_nominal_rms_error_px": per_model["paper_nominal"]["rms_error_px"],
        "training_rms_residual_px": cal.rms_residual_px,
        "training_max_residual_px": cal.max_residual_px,
        "n_dots_held_out": c["n_dots"],
        "target": f"calibrated RMS <= {TARGET_RMS_PX} px and max <= {TARGET_MAX_PX} px",
        "target_met": bool(ok),
    }
    result = {
        "experiment": "geometry",
        "command": "spectralgrasp experiment geometry" + (" --quick" if quick else ""),
        "quick": quick,
        "seed": seed,
        "grid": {
            "shape": list(grid.shape),
            "pixel_mm": list(grid.pixel_mm),
            "x_mm": [float(grid.x_mm[0]), float(grid.x_mm[-1])],
            "y_mm": [float(grid.y_mm[0]), float(grid.y_mm[-1])],
        },
        "camera": test.metadata.get("camera"),
        "training_target": train.target,
        "held_out_target": test.target,
        "models": per_model,
        "calibration": {
            "rms_residual_px": cal.rms_residual_px,
            "max_residual_px": cal.max_residual_px,
            "rms_residual_mm": cal.rms_residual_mm,
            "n_points": cal.n_points,
            "n_rejected": cal.n_rejected,
            "fitted": {k: getattr(cal.geometry, k) for k in cal.parameters},
            "nominal": {k: getattr(nominal, k) for k in cal.parameters},
            "uncertainty": cal.uncertainty,
        },
        # The simulator's as-built truth, for the reader only (the calibration never reads it).
        "as_built_truth": train.metadata.get("sim_truth"),
        "summary": summary,
        "runtime_s": time.perf_counter() - t0,
    }
    write_json(json_path, result)
    _plot(json_path.with_suffix(".png"), vectors, per_model, grid)
    return ExperimentResult("geometry", result, json_path)


def _plot(path: Path, vectors: dict, figures: dict, grid) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    titles = {
        "paper_nominal": "paper formulas, nominal",
        "exact_nominal": "exact model, nominal",
        "calibrated": "exact model, calibrated",
    }
    fig, axes = plt.subplots(1, len(vectors), figsize=(5.2 * len(vectors), 7.0), sharey=True)
    for ax, (name, (xy, err)) in zip(np.atleast_1d(axes), vectors.items()):
        f = figures[name]
        rms = np.sqrt(np.mean(np.sum(err**2, axis=1))) if err.size else 1.0
        # Each panel has its own arrow scale (errors differ ~100x between panels); the key says it.
        key_mm = float(10 ** np.floor(np.log10(max(rms, 1e-3)) + 0.3))
        q = ax.quiver(
            xy[:, 0],
            xy[:, 1],
            err[:, 0],
            err[:, 1],
            angles="xy",
            scale_units="xy",
            scale=key_mm / 20.0,
            color="tab:red",
            width=0.005,
        )
        ax.quiverkey(
            q, 0.70, 0.03, key_mm, f"error {key_mm:g} mm", labelpos="E", coordinates="axes", fontproperties={"size": 8}
        )
        ax.plot(xy[:, 0], xy[:, 1], "k.", ms=3)
        ax.set_xlim(grid.x_mm[0] - 20, grid.x_mm[-1] + 20)
        ax.set_ylim(grid.y_mm[0] - 45, grid.y_mm[-1] + 20)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        rms_px = f["rms_error_px"]
        ax.set_title(
            f"{titles.get(name, name)}\nRMS {rms_px:.2f} px, max {f['max_error_px']:.2f} px (n={f['n_dots']})"
            if rms_px is not None
            else f"{titles.get(name, name)}\nno dots found",
            fontsize=10,
        )
    np.atleast_1d(axes)[0].set_ylabel("y (mm)")
    fig.suptitle("Dot position error on a held-out scan (arrows: error, scaled per panel)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
