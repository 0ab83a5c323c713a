"""Experiment 1: spatial resolution vs working height (USAF 1951 chart through the simulated PRISM).

`spectralgrasp experiment resolution --json out/resolution.json [--quick]`

Procedure, per working height (330, 380, 450, 550, 600 mm; the paper's "Spatial Resolution"):

1. Move the table (sim.rig.AsBuiltRig.at_working_height: the as-built errors stay) and refocus the
   lens on the table at nadir (Lens.focus_distance_mm = None: the operator refocuses at every height).
2. Scan a USAF 1951 chart (sim.targets.USAF1951, groups -2..2, scale 1, bright bars on black, centred
   near the nadir point) with the as-built rig; the scan carries the NOMINAL geometry. Near the
   sampling limit a bar pattern's contrast depends on where it falls between samples (phase), so the
   chart is scanned at `placements` positions shifted by fractions of a pixel (k / P of the nadir
   pixel along x and of the row spacing along y, k = 0..P-1), as one would move a chart between shots.
3. Reconstruct with `cube.reconstruct.reconstruct` (ExactModel of the nominal geometry, default metric
   grid) and average the bands into one image.
4. Register the chart: the centroids of its four fiducial squares give an affine map chart -> image
   (the nominal model misplaces points by ~1-2 mm; registration is what a person reading a chart by
   eye does implicitly).
5. For every element and orientation, sample the image (bilinear) at the three bar centres and the
   two gap centres, each averaged along the central 60 % of the bar length, allowing +-0.15 line
   widths for the registration's residual. CRITERION: the Michelson contrast
   C = (min bars - max gaps) / (min bars + max gaps), median over the placements, is >= 0.2 (all three
   bars separated by darker gaps), AND the element's frequency is at most the Nyquist frequency of the
   image grid along the profile (1 / (2 grid spacing)): finer "bars" can only be aliases. The limit
   is the last element, coarse to fine, before the first failure.

Reported per height: lp_per_mm_x (bars along y, profile along x: the slit direction), lp_per_mm_y (bars
along x, profile along y: the scan direction), lp_per_mm (both orientations resolved),
min_resolvable_mm (line width = 1 / (2 lp/mm)), group, element, and the paper's values beside.

Camera: the VNIR preset's optics and full spatial sampling (512 px, 871 rows), with 8 bands
(summing-binned, 500-800 nm) since resolution is not spectral, and no defective elements; 4 x 4
sub-rays per pixel and frame, 4 placements. `quick`: heights 330 and 600 mm, a 192-px ROI of the same
sensor, 4 bands, 3 x 3 sub-rays, 2 placements.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.experiments.result import ExperimentResult
from spectralgrasp.sim.optics import Supersampling
from spectralgrasp.sim.rig import VNIR, AsBuiltRig, CameraSpec, as_built, nominal_geometry
from spectralgrasp.sim.targets import USAF1951
from spectralgrasp.util_io import atomic_path, write_json

HEIGHTS_MM = (330.0, 380.0, 450.0, 550.0, 600.0)
QUICK_HEIGHTS_MM = (330.0, 600.0)
# The paper's Fig. "spatial_resolution" (docs/reference-data.md, reference configuration).
PAPER = {330.0: (4.0, 0.13), 380.0: (3.56, 0.14), 450.0: (2.24, 0.22), 550.0: (1.78, 0.28), 600.0: (1.41, 0.35)}
CONTRAST_THRESHOLD = 0.2
SHIFT_SEARCH_LINE_WIDTHS = 0.15
CRITERION = (
    "Michelson contrast C = (min of the 3 bar values - max of the 2 gap values) / (min bars + max gaps), "
    f"median over sub-pixel chart placements, >= {CONTRAST_THRESHOLD}; values = band-mean reflectance "
    "sampled bilinearly at bar/gap centres, averaged along the central 60 % of the bar length, within +-"
    f"{SHIFT_SEARCH_LINE_WIDTHS} line widths of the fiducial-registered position; and the element's "
    "frequency <= the image grid's Nyquist frequency along the profile; limit = last element resolved "
    "before the first failure, coarse to fine"
)


def resolution_camera(quick: bool) -> CameraSpec:
    """The VNIR sensor with few (summed) bands; `quick`: a 192-px ROI of it.

    A unit without dead or hot elements: reconstruct masks a defective element's whole pixel, and a
    masked curve through a bar group would make it unreadable rather than unresolved.
    """
    n_bands = 4 if quick else 8
    lo, hi = 500.0, 800.0
    cam = dataclasses.replace(
        VNIR,
        name=f"VNIR optics, {n_bands} binned bands (resolution experiment)",
        n_bands=n_bands,
        wavelength_min_nm=lo,
        wavelength_max_nm=hi,
        fwhm_nm=(hi - lo) / (n_bands - 1),
        default_exposure_s=None,
        n_dead=0,
        n_hot=0,
    )
    if quick:
        cam = dataclasses.replace(cam, width_px=192, full_width_px=VNIR.width_px)
    return cam


def _bilinear(img: np.ndarray, x_mm: np.ndarray, y_mm: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Image values at table points (NaN outside or where a neighbour is NaN)."""
    from scipy.ndimage import map_coordinates

    ix = (np.asarray(x_mm) - gx[0]) / (gx[1] - gx[0])
    iy = (np.asarray(y_mm) - gy[0]) / (gy[1] - gy[0])
    return map_coordinates(img, [iy.ravel(), ix.ravel()], order=1, mode="constant", cval=np.nan).reshape(np.shape(x_mm))


def _centroid(img: np.ndarray, gx: np.ndarray, gy: np.ndarray, center: np.ndarray, half_mm: float) -> np.ndarray | None:
    jx = np.flatnonzero(np.abs(gx - center[0]) <= half_mm)
    iy = np.flatnonzero(np.abs(gy - center[1]) <= half_mm)
    if jx.size < 3 or iy.size < 3:
        return None
    sub = img[np.ix_(iy, jx)]
    if not np.all(np.isfinite(sub)):
        sub = np.where(np.isfinite(sub), sub, np.nanmedian(sub))
    lo, hi = np.percentile(sub, 5), np.percentile(sub, 95)
    wgt = np.clip(sub - 0.5 * (lo + hi), 0.0, None)
    if wgt.sum() <= 0:
        return None
    X, Y = np.meshgrid(gx[jx], gy[iy])
    return np.array([(wgt * X).sum() / wgt.sum(), (wgt * Y).sum() / wgt.sum()])


def register_chart(img: np.ndarray, gx: np.ndarray, gy: np.ndarray, chart: USAF1951) -> np.ndarray:
    """Affine 2x3 matrix A: table-frame chart point p -> image point A @ [p, 1] (fiducial centroids)."""
    nominal = chart.fiducials_mm()
    side = chart.fiducial_mm
    found = []
    for c in nominal:
        est = _centroid(img, gx, gy, c, 0.5 * side + 4.0)  # coarse: the as-built rig misplaces by ~1-2 mm
        if est is not None:
            est = _centroid(img, gx, gy, est, 0.5 * side + 1.5)
        found.append(est)
    ok = [i for i, f in enumerate(found) if f is not None]
    if len(ok) < 3:
        return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # fall back to the nominal placement
    src = np.hstack([nominal[ok], np.ones((len(ok), 1))])
    dst = np.array([found[i] for i in ok])
    a, *_ = np.linalg.lstsq(src, dst, rcond=None)
    return a.T


def element_contrast(img: np.ndarray, gx: np.ndarray, gy: np.ndarray, affine: np.ndarray, el: dict) -> float:
    """Best Michelson contrast of one element's three-bar profile (module docstring)."""
    w = el["line_width_mm"]
    c = np.asarray(el["center_mm"], dtype=np.float64)
    across = np.array([1.0, 0.0]) if el["orientation"] == "bars_along_y" else np.array([0.0, 1.0])
    along = np.array([across[1], across[0]])
    lin, off = affine[:, :2], affine[:, 2]
    best = -1.0
    along_pts = np.linspace(-1.5 * w, 1.5 * w, 7)
    for shift in np.linspace(-SHIFT_SEARCH_LINE_WIDTHS, SHIFT_SEARCH_LINE_WIDTHS, 5) * w:
        pos = np.array([-2.0, 0.0, 2.0, -1.0, 1.0]) * w + shift  # 3 bar centres, then 2 gap centres
        pts = c[None, None, :] + pos[:, None, None] * across + along_pts[None, :, None] * along  # (5, 7, 2)
        img_pts = pts @ lin.T + off
        vals = _bilinear(img, img_pts[..., 0], img_pts[..., 1], gx, gy)
        if not np.all(np.isfinite(vals)):
            continue
        v = vals.mean(axis=1)
        bars, gaps = v[:3].min(), v[3:].max()
        if bars + gaps > 0:
            best = max(best, (bars - gaps) / (bars + gaps))
    return float(best)


def resolved_limit(
    elements: list[dict],
    contrasts: list[float],
    orientations: tuple[str, ...],
    nyquist_lp_per_mm: dict[str, float] | None = None,
) -> dict | None:
    """Finest (group, element) resolved in all `orientations`, stopping at the first failure.

    nyquist_lp_per_mm: per orientation, the highest frequency the image grid can carry along the
    profile; elements above it count as unresolved whatever their contrast.
    """
    nyq = nyquist_lp_per_mm or {}
    table: dict[tuple[int, int], dict[str, float]] = {}
    for el, c in zip(elements, contrasts):
        table.setdefault((el["group"], el["element"]), {})[el["orientation"]] = c
    last = None
    for key in sorted(table, key=lambda ge: usaf_lp(*ge)):
        lp = usaf_lp(*key)
        if all(
            table[key].get(o, -1.0) >= CONTRAST_THRESHOLD and lp <= nyq.get(o, math.inf) * (1 + 1e-9)
            for o in orientations
        ):
            last = key
        else:
            break
    if last is None:
        return None
    lp = usaf_lp(*last)
    return {"group": last[0], "element": last[1], "lp_per_mm": lp, "min_resolvable_mm": 1.0 / (2.0 * lp)}


def usaf_lp(group: int, element: int) -> float:
    return 2.0 ** (group + (element - 1) / 6.0)


def measure_height(
    height_mm: float, quick: bool, seed: int, rig: AsBuiltRig | None = None, placements: int | None = None
) -> dict[str, Any]:
    """Scan + reconstruct + read the chart at one working height (module docstring)."""
    from spectralgrasp.cube.reconstruct import reconstruct
    from spectralgrasp.devices.sim_prism import simulate_scan

    camera = resolution_camera(quick)
    rig = (rig or as_built()).with_camera(camera).at_working_height(height_mm)
    ss = Supersampling(3, 3) if quick else Supersampling(4, 4)
    n_place = placements or (2 if quick else 4)
    g = nominal_geometry(rig)
    lo, hi = g.theta_range_rad
    row_mm = g.working_height_mm * 2 * (hi - lo) / (g.rows - 1)
    t_scan = t_rec = 0.0
    per_placement = []
    crop = None
    for k in range(n_place):
        chart = USAF1951(center_mm=(k / n_place * g.nadir_pixel_mm, k / n_place * row_mm))
        t0 = time.perf_counter()
        scan = simulate_scan(chart, seed=seed + k, rig=rig, supersampling=ss)
        t1 = time.perf_counter()
        cube = reconstruct(scan)
        t_scan, t_rec = t_scan + t1 - t0, t_rec + time.perf_counter() - t1
        with np.errstate(invalid="ignore"):
            img = np.nanmean(cube.reflectance, axis=2)
        gx, gy = cube.x_mm, cube.y_mm
        affine = register_chart(img, gx, gy, chart)
        elements = chart.elements()
        per_placement.append([element_contrast(img, gx, gy, affine, el) for el in elements])
        if crop is None:
            half = np.array(chart.extent_chart_mm)
            jx = np.flatnonzero(np.abs(gx) <= half[0] + 3)
            iy = np.flatnonzero(np.abs(gy) <= half[1] + 3)
            crop = (img[np.ix_(iy, jx)], [gx[jx[0]], gx[jx[-1]], gy[iy[0]], gy[iy[-1]]], affine)
    contrasts = np.median(np.array(per_placement), axis=0).tolist()
    grid = {"x": float(gx[1] - gx[0]), "y": float(gy[1] - gy[0])}
    nyq = {"bars_along_y": 0.5 / grid["x"], "bars_along_x": 0.5 / grid["y"]}
    lim_x = resolved_limit(elements, contrasts, ("bars_along_y",), nyq)
    lim_y = resolved_limit(elements, contrasts, ("bars_along_x",), nyq)
    lim = resolved_limit(elements, contrasts, ("bars_along_y", "bars_along_x"), nyq)
    paper = PAPER.get(float(height_mm))
    return {
        "working_height_mm": float(height_mm),
        "lp_per_mm_x": lim_x and lim_x["lp_per_mm"],
        "lp_per_mm_y": lim_y and lim_y["lp_per_mm"],
        "lp_per_mm": lim and lim["lp_per_mm"],
        "min_resolvable_mm": lim and lim["min_resolvable_mm"],
        "group": lim and lim["group"],
        "element": lim and lim["element"],
        "paper_lp_per_mm": paper[0] if paper else None,
        "paper_min_resolvable_mm": paper[1] if paper else None,
        "nadir_pixel_mm": g.nadir_pixel_mm,
        "nadir_row_spacing_mm": row_mm,
        "grid_pixel_mm": grid,
        "nyquist_lp_per_mm": {"x": nyq["bars_along_y"], "y": nyq["bars_along_x"]},
        "placements": n_place,
        "registration_affine_first_placement": crop[2].tolist(),
        "elements": [
            {
                "group": el["group"],
                "element": el["element"],
                "orientation": el["orientation"],
                "lp_per_mm": el["lp_per_mm"],
                "contrast_median": c,
                "contrast_per_placement": [pp[i] for pp in per_placement],
            }
            for i, (el, c) in enumerate(zip(elements, contrasts))
        ],
        "timing_s": {"scan": t_scan, "reconstruct": t_rec},
        "_crop": crop[0],
        "_crop_extent": crop[1],
    }


def _figure(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(rows)
    fig = plt.figure(figsize=(4 + 2.6 * n, 4.2))
    ax = fig.add_subplot(1, n + 1, 1)
    h = [r["working_height_mm"] for r in rows]
    for key, label, style in (
        ("lp_per_mm_x", "ours, along x (slit)", "o-"),
        ("lp_per_mm_y", "ours, along y (scan)", "s-"),
        ("lp_per_mm", "ours, both", "k^-"),
    ):
        ax.plot(h, [r[key] if r[key] is not None else np.nan for r in rows], style, label=label)
    hp = sorted(PAPER)
    ax.plot(hp, [PAPER[k][0] for k in hp], "r--", label="paper")
    ax.set_xlabel("working height (mm)")
    ax.set_ylabel("resolved (lp/mm)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title("USAF 1951, simulated PRISM", fontsize=9)
    for i, r in enumerate(rows):
        a = fig.add_subplot(1, n + 1, i + 2)
        a.imshow(r["_crop"], origin="lower", cmap="gray", extent=r["_crop_extent"], vmin=0, vmax=0.9)
        a.set_title(f"{r['working_height_mm']:.0f} mm: {r['lp_per_mm'] or 0:.2f} lp/mm", fontsize=9)
        a.set_xlabel("x (mm)", fontsize=7)
        a.tick_params(labelsize=6)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def run(json_path: Path, quick: bool = False, seed: int = 0) -> ExperimentResult:
    """Run the experiment, write the JSON and a PNG beside it; returns the JSON's content."""
    json_path = Path(json_path)
    heights = QUICK_HEIGHTS_MM if quick else HEIGHTS_MM
    t0 = time.perf_counter()
    rows = [measure_height(h, quick, seed) for h in heights]
    rig = as_built().with_camera(resolution_camera(quick))
    ss = Supersampling(3, 3) if quick else Supersampling(4, 4)
    g = nominal_geometry(rig)
    lo, hi = g.theta_range_rad
    row_mm = g.working_height_mm * 2 * (hi - lo) / (g.rows - 1)
    notes = (
        f"Sampling limit: at the reference height (348 mm) one pixel covers {g.nadir_pixel_mm:.3f} mm along x "
        f"(38 deg lens over 512 px), and {g.rows} rows over the 72 deg sweep are {row_mm:.3f} mm apart at nadir "
        f"({g.working_height_mm:.0f} mm x {math.degrees(2 * (hi - lo) / (g.rows - 1)):.4f} deg); the default metric "
        "grid resamples at a similar spacing (grid_pixel_mm per height). Nyquist is therefore below ~0.9 lp/mm at 348 mm and falls in proportion to the "
        "ray length at larger heights, before blur (pixel + slit + motion over the exposure + defocus + lens PSF). "
        "The paper's 4 lp/mm (0.13 mm lines) cannot be reached with these pixels; what the table shows is what "
        "this rig resolves. The paper's figures are not targets and nothing here was tuned to them."
    )
    result = {
        "experiment": "resolution",
        "quick": bool(quick),
        "summary": {
            f"{r['working_height_mm']:.0f}": {
                "ours_lp_per_mm": r["lp_per_mm"],
                "paper_lp_per_mm": r["paper_lp_per_mm"],
                "ours_min_resolvable_mm": r["min_resolvable_mm"],
                "paper_min_resolvable_mm": r["paper_min_resolvable_mm"],
            }
            for r in rows
        },
        "heights": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows],
        "paper": [
            {"working_height_mm": h, "lp_per_mm": PAPER[h][0], "min_resolvable_mm": PAPER[h][1]} for h in sorted(PAPER)
        ],
        "criterion": CRITERION,
        "chart": {
            "standard": "MIL-STD-150A (USAF 1951)",
            "groups": [-2, -1, 0, 1, 2],
            "scale": 1,
            "line_width_mm": "1 / (2 * 2**(group + (element - 1) / 6))",
            "tones": "bright 0.80 on dark 0.04",
        },
        "rig": {
            "camera": rig.camera.name,
            "width_px": rig.camera.width_px,
            "rows": g.rows,
            "pixel_pitch_um": rig.camera.pixel_pitch_um,
            "focal_length_mm": rig.focal_length_mm,
            "f_number": rig.lens.f_number,
            "focus": "refocused at nadir at every height",
            "lens_blur_sigma_px": rig.lens.blur_sigma_px,
            "slit_width_px": rig.camera.slit_width_px,
            "supersampling": dataclasses.asdict(ss),
            "placements": rows[0]["placements"],
            "as_built_errors": rig.truth_dict(),
            "model": "reconstruct(scan) with the nominal geometry (ExactModel), default metric grid",
        },
        "notes": notes,
        "runtime_s": time.perf_counter() - t0,
    }
    write_json(json_path, result)
    _figure(json_path.with_suffix(".png"), rows)
    return ExperimentResult("resolution", result, json_path)
