"""Benchmark `scene_generate`: one full 871 x 512 textile scene, imaged and labelled.

Stages timed separately (median over the runs): building the scene (placement + rasters),
the simulated PRISM scan (`devices.sim_prism.simulate_scan`, which calls the scene's
`reflectance_at` for every sub-ray), the reconstruction to the corrected cube, and the ground truth
on the cube's grid. Also the scene's own lookup speed: `reflectance_at` for 1 M points at the
simulator's wavelength count. Target (issue "The textile world"): <= 5 s for the whole chain. Dark and white references are
recorded once per session (the first, warm-up scan, reported as `first_scan_with_references_s`)
and reused, as in a real cell.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from spectralgrasp.bench import benchmark

TARGET_S = 5.0


def _chain(seed: int, references: Any = None) -> tuple[dict[str, float], Any]:
    from spectralgrasp.cube.reconstruct import reconstruct
    from spectralgrasp.devices.sim_prism import simulate_scan
    from spectralgrasp.world.scenes import make_scene

    t = {}
    t0 = time.perf_counter()
    scene = make_scene(seed=seed, layout="cluttered" if seed % 2 else "discrete")
    t1 = time.perf_counter()
    raw = simulate_scan(scene, seed=seed, references=references)
    t2 = time.perf_counter()
    cube = reconstruct(raw)
    t3 = time.perf_counter()
    scene.ground_truth(cube.x_mm, cube.y_mm)
    t4 = time.perf_counter()
    t.update(scene_s=t1 - t0, simulate_scan_s=t2 - t1, reconstruct_s=t3 - t2, ground_truth_s=t4 - t3, total_s=t4 - t0)
    return t, (raw, cube)


@benchmark("scene_generate")
def scene_generate(runs: int = 3) -> dict[str, Any]:
    from spectralgrasp.devices.sim_prism import scan_references
    from spectralgrasp.world.scenes import make_scene

    # Warm-up (numba compilation, caches) and the session's references: a cell records dark and
    # white once at start-up, so a scene's cost is the scene sweep alone. The first scan, with its
    # references, is reported separately.
    t_first, (raw0, _) = _chain(100)
    references = scan_references(raw0)
    stages: list[dict[str, float]] = []
    for i in range(runs):
        t, (raw, cube) = _chain(i, references)
        stages.append(t)
    totals = [s["total_s"] for s in stages]
    breakdown = {k: statistics.median(s[k] for s in stages) for k in stages[0] if k != "total_s"}
    # the scene's lookup alone
    scene = make_scene(seed=0)
    wl = np.linspace(400.0, 1000.0, 111)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-155, 155, 1_000_000), rng.uniform(-248, 258, 1_000_000)
    scene.reflectance_at(x[:10], y[:10], wl)
    lookups = []
    for _ in range(3):
        t0 = time.perf_counter()
        scene.reflectance_at(x, y, wl)
        lookups.append(time.perf_counter() - t0)
    h, w, b = cube.shape
    return {
        "median_s": statistics.median(totals),
        "min_s": min(totals),
        "max_s": max(totals),
        "runs": runs,
        "pixels": h * w,
        "bands": b,
        "frames": raw.n_frames,
        "breakdown_median_s": breakdown,
        "first_scan_with_references_s": t_first["total_s"],
        "reflectance_at_1M_points_111_wl_s": statistics.median(lookups),
        "target_s": TARGET_S,
        "meets_target": statistics.median(totals) <= TARGET_S,
    }
