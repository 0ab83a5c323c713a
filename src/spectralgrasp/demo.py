"""`spectralgrasp demo`: the simulated cell end to end, as far as it is built.

Today: a simulated PRISM scan of a textile scene (or, if the textile world is unavailable,
a test chart) -> raw scan file -> calibrated, distortion-corrected cube -> pseudo-RGB PNG.
"""

from __future__ import annotations

import time
from pathlib import Path

from rich.console import Console

from spectralgrasp.util_io import write_json


def run_demo(out: Path, seed: int = 0, quick: bool = False, console: Console | None = None) -> dict[str, Path]:
    from spectralgrasp.cube.cubefile import pseudo_rgb, save_png, write_cube
    from spectralgrasp.cube.reconstruct import reconstruct
    from spectralgrasp.cube.scanfile import write_scan
    from spectralgrasp.devices.sim_prism import simulate_scan
    from spectralgrasp.sim.targets import make_target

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

    scene = step("build the simulated scene", lambda: make_target("textiles", seed=seed))
    raw = step("simulated PRISM scan (dark, white sweep, scene sweep)", lambda: simulate_scan(scene, seed=seed, quick=quick))
    written = {"raw scan": out / "scan.h5", "corrected cube": out / "cube.h5",
               "pseudo-RGB": out / "pseudo_rgb.png", "summary": out / "summary.json"}
    step("write raw scan", lambda: write_scan(written["raw scan"], raw))
    cube = step("reconstruct + calibrate + correct", lambda: reconstruct(raw))
    step("write corrected cube", lambda: write_cube(written["corrected cube"], cube))
    step("pseudo-RGB picture", lambda: save_png(written["pseudo-RGB"], pseudo_rgb(cube)))
    h, w, b = cube.shape
    summary = {
        "scene": type(scene).__name__,
        "frames": raw.n_frames, "sensor_bands": raw.n_bands, "width_px": raw.width,
        "cube_shape": [h, w, b], "grid_mm": {"dx": cube.pixel_mm[1], "dy": cube.pixel_mm[0]},
        "x_range_mm": [float(cube.x_mm[0]), float(cube.x_mm[-1])],
        "y_range_mm": [float(cube.y_mm[0]), float(cube.y_mm[-1])],
        "valid_fraction": float(cube.valid.mean()),
        "timings_s": timings,
    }
    write_json(written["summary"], summary)
    return written
