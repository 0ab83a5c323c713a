"""`spectralgrasp demo`: the whole simulated cell, end to end.

1. A textile scene (8 pieces of the four fibres in four colours; `--quick`: 4) and a simulated PRISM
   scan -> raw scan file -> calibrated, distortion-corrected cube -> pseudo-RGB PNG (as before).
2. The cell in MuJoCo: the MZ04-class arm with the Bernoulli cup, four bins (one per fibre), the
   pieces spawned where the scene put them.
3. Perception: segment -> classify -> objects -> suction -> decide (perception.pipeline); if the
   perception package is not installed, the ground-truth oracle stands in (and the report says so).
4. The sorting loop: scan -> perceive -> pick -> place -> verify by the next scan, until the table is
   empty or nothing is pickable. Perception uses the shipped textile model (perception/default_model)
   on the full VNIR camera; `--quick` uses the binned VNIR camera (56 bands, same optics and pixels:
   cell.sensors.binned_vnir) and the Gaussian baseline fitted on two scans of other pieces.
5. report/index.html (pictures, outcome table, timings), summary.json, and with `rerun` a rerun-sdk
   recording of the run.
"""

from __future__ import annotations

import time
from pathlib import Path

from rich.console import Console

from spectralgrasp.util_io import write_json


def run_demo(
    out: Path,
    seed: int = 0,
    quick: bool = False,
    console: Console | None = None,
    rerun: Path | None = None,
    sort: bool = True,
) -> dict[str, Path]:
    from spectralgrasp.cube.cubefile import pseudo_rgb, save_png, write_cube
    from spectralgrasp.cube.reconstruct import reconstruct
    from spectralgrasp.cube.scanfile import write_scan
    from spectralgrasp.devices.sim_prism import simulate_scan
    from spectralgrasp.world.scenes import make_scene

    console = console or Console(stderr=True)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    def step(name: str, fn):
        t0 = time.perf_counter()
        with console.status(f"{name}..."):
            result = fn()
        timings[name] = round(time.perf_counter() - t0, 3)
        console.print(f"[green]done[/] {name} ({timings[name]:.2f} s)")
        return result

    n_pieces = 4 if quick else 8
    scene = step("build the simulated scene", lambda: make_scene(seed=seed, layout="discrete", n_pieces=n_pieces))
    raw = step(
        "simulated PRISM scan (dark, white sweep, scene sweep)", lambda: simulate_scan(scene, seed=seed, quick=quick)
    )
    written = {
        "raw scan": out / "scan.h5",
        "corrected cube": out / "cube.h5",
        "pseudo-RGB": out / "pseudo_rgb.png",
        "summary": out / "summary.json",
    }
    step("write raw scan", lambda: write_scan(written["raw scan"], raw))
    cube = step("reconstruct + calibrate + correct", lambda: reconstruct(raw))
    step("write corrected cube", lambda: write_cube(written["corrected cube"], cube))
    prgb = pseudo_rgb(cube)
    step("pseudo-RGB picture", lambda: save_png(written["pseudo-RGB"], prgb))
    h, w, b = cube.shape
    summary = {
        "scene": type(scene).__name__,
        "pieces": len(scene.pieces),
        "frames": raw.n_frames,
        "sensor_bands": raw.n_bands,
        "width_px": raw.width,
        "cube_shape": [h, w, b],
        "grid_mm": {"dx": cube.pixel_mm[1], "dy": cube.pixel_mm[0]},
        "x_range_mm": [float(cube.x_mm[0]), float(cube.x_mm[-1])],
        "y_range_mm": [float(cube.y_mm[0]), float(cube.y_mm[-1])],
        "valid_fraction": float(cube.valid.mean()),
    }
    if sort:
        summary["sorting"] = _sort(scene, raw, cube, seed, quick, out, step, written, rerun, console, timings)
    summary["timings_s"] = timings
    write_json(written["summary"], summary)
    return written


def _sort(scene, raw, cube, seed, quick, out, step, written, rerun, console, timings) -> dict:
    from spectralgrasp.cell.arm_executor import ArmExecutor
    from spectralgrasp.cell.layout import fibre_bins
    from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
    from spectralgrasp.cell.report import CellRun, write_report, write_rerun
    from spectralgrasp.cell.sensors import HsiScanner, PerceptionPerceiver, binned_vnir
    from spectralgrasp.cell.sim_robot import arm_cell
    from spectralgrasp.cube.cubefile import pseudo_rgb
    from spectralgrasp.records.writer import RunRecorder

    cell = step("build the MuJoCo cell (arm, cup, bins, pieces)", lambda: arm_cell(scene))
    cell.settle(0.3)
    bins = fibre_bins(cell.layout)
    renders = {"before (overview)": cell.render("overview"), "before (top)": cell.render("top")}
    feed = ScanFeed()
    first: dict = {}
    if quick:  # binned camera, the Gaussian baseline fitted on two scans of other pieces
        from spectralgrasp.experiments.sorting import SortingSetup, fit_classifier

        scanner = HsiScanner(seed=seed, camera=binned_vnir())
        setup = SortingSetup(scenario="discrete", sensor="hsi", seed=seed, quick=True, executor="arm")
        from spectralgrasp.world.materials import DYES

        clf = step(
            "fit the pixel classifier on 2 scans of other pieces",
            lambda: fit_classifier(setup, scanner, dyes=tuple(DYES)),
        )
        pname = "perception.pipeline (spectral segmenter; Gaussian PCA+QDA pixel classifier fitted on 2 scans of other pieces)"
    else:  # the full VNIR camera and the shipped textile model (the paper's network)
        from spectralgrasp.devices.sim_prism import scan_references
        from spectralgrasp.perception.classify import load_classifier

        scanner = HsiScanner(seed=seed)
        scanner._refs = scan_references(raw)  # same rig, camera and seed: this session's darks and white
        clf = step("load the shipped textile model", lambda: load_classifier(None))
        pname = "perception.pipeline (spectral segmenter; the shipped textile model 'ours', full VNIR sensor)"
    perceiver = PerceptionPerceiver(clf, bins, cell.cup_params.radius_mm)

    def scan(sc):
        c, t = scanner(sc)
        first.setdefault("cube", c)
        return c, t

    def on_cycle(info):
        if "objects" not in first:
            last = getattr(perceiver, "last", None)
            if last is not None:
                first["objects"], first["decision"], first["perception"] = last.objects, last.decision, last
        r = info["pick"]
        console.print(f"  pick {r.cycle + 1}: {r.label or '-'} -> {r.bin_name or '-'} {r.reason}")

    ex = ArmExecutor(cell)
    written["run record"] = out / "run.mcap"
    recorder = RunRecorder(written["run record"], {"demo": {"seed": seed, "quick": quick}}, cell, bins)
    try:
        res = step(
            "sort: scan, perceive, pick, place, verify by the next scan",
            lambda: run_sorting(
                cell,
                perceiver,
                ex,
                bins,
                scanner=scan,
                feed=feed,
                config=LoopConfig(),
                on_cycle=on_cycle,
                recorder=recorder,
            ),
        )
    finally:
        recorder.close()
    renders["after (overview)"] = cell.render("overview")
    renders["after (top)"] = cell.render("top")
    view = first.get("cube") if first.get("cube") is not None else cube
    objects, decision = first.get("objects", ()), first.get("decision")
    run = CellRun(
        title="SpectralGrasp demo: the simulated sorting cell",
        result=res,
        layout=cell.layout,
        bins=bins,
        perception_name=pname,
        executor_name=ex.name,
        pseudo_rgb=pseudo_rgb(view),
        grid_mm=(view.x_mm, view.y_mm),
        objects=objects,
        decision=decision,
        renders=renders,
        timings_s=dict(timings),
        notes=[f"Loop scans: {getattr(scanner.camera, 'name', 'VNIR')} on the simulated PRISM."],
    )
    if "perception" in first:  # what `spectralgrasp perceive` writes, for the first scan of the table
        from spectralgrasp.cube.cubefile import save_png
        from spectralgrasp.perception.pipeline import overlay, to_json

        written["objects"], written["perception overlay"] = out / "objects.json", out / "perception.png"
        write_json(written["objects"], to_json(first["perception"], source="first scan of the demo"))
        save_png(written["perception overlay"], overlay(first["perception"], pseudo_rgb(view)))
    written["report"] = step("write the HTML report", lambda: write_report(out / "report", run))
    if rerun is not None:
        written["rerun recording"] = step("write the rerun recording", lambda: write_rerun(Path(rerun), run))
    fails = res.failures()
    why = ", ".join(f"{k} {v}" for k, v in fails.items() if v) or "none"
    console.print(
        f"[bold]{res.n_success} of {len(res.pieces)} pieces in their bins[/]; {len(res.picks)} picks, "
        f"{res.picks_per_hour:.0f} picks/h simulated; failures: {why}"
    )
    return {
        "pieces": len(res.pieces),
        "in_their_bins": res.n_success,
        "picks": len(res.picks),
        "scans": res.scans,
        "stop_reason": res.stop_reason,
        "failures": fails,
        "accounted_for": res.accounted_for,
        "picks_per_hour_sim": round(res.picks_per_hour, 1),
        "sim_time_s": round(res.sim_time_s, 2),
        "perception": pname,
        "outcomes": [
            {"piece": p.sample_id, "fibre": p.fibre, "where": p.where, "success": p.success, "cause": p.cause}
            for p in res.pieces
        ],
    }
