"""Reconstruction benchmarks: a full 871-frame, 448 x 512 scan -> 871 x 512 x 350 float32 cube.

`reconstruct_full_scan`: the batch path (`cube.reconstruct.reconstruct`, bands 49:399 as in the
release), compared with a plain numpy copy of the same number of output bytes (np.copyto from
one preallocated 871 x 512 x 350 float32 array into another: the floor for writing the cube),
and with a copy into freshly allocated memory (what any function returning a new cube pays for
page faults).

`reconstruct_streaming`: `StreamingReconstructor.push` per frame (the work done while the camera
runs) against the camera's line rate (one frame per image row at 3 rpm: ~435 lines/s,
devices.acquisition.AcquisitionConfig), and `finalize` (the work after the sweep).

Input: synthetic random uint16 frames of the right shape with a realistic angle stream (the
sweep from just before the facet to just past it, encoder jitter of 5 % of a step); the white
reference is a 32-bin sweep, the acquisition's default. Pixel values do not change the work.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from spectralgrasp.bench import benchmark, timed

BANDS = slice(49, 399)  # the release keeps 350 of the 448 channels (docs/reference-data.md)
N_BANDS, WIDTH = 448, 512  # FX10-class sensor frame (docs/reference-data.md)
RUNS = 5


def synthetic_scan(seed: int = 0):
    from spectralgrasp.cube.geometry import PrismGeometry
    from spectralgrasp.cube.scanfile import RawScan

    g = PrismGeometry()
    rng = np.random.default_rng(seed)
    lo, hi = g.theta_range_rad
    step = g.theta_step_rad
    n = g.rows + 4  # two run-in frames at each end
    theta = np.linspace(hi + 2 * step, lo - 2 * step, n) + rng.normal(0.0, 0.05 * step, n)
    frames = rng.integers(64, 4000, (n, N_BANDS, WIDTH), dtype=np.uint16)
    dark = rng.integers(60, 70, (16, N_BANDS, WIDTH), dtype=np.uint16)
    white = rng.integers(3000, 3600, (32, N_BANDS, WIDTH), dtype=np.uint16)
    return RawScan(
        frames=frames,
        motor_angle_rad=theta,
        timestamp_s=np.arange(n) / 435.0,
        wavelength_nm=np.linspace(400.0, 1000.0, N_BANDS),
        dark=dark,
        white=white,
        geometry=g,
        white_motor_angle_rad=np.linspace(hi, lo, 32),
    ).validate("benchmark")


def _copy_baselines(shape: tuple[int, ...]) -> dict:
    src = np.random.default_rng(1).random(shape, dtype=np.float32)
    dst = np.empty_like(src)
    warm = timed(lambda: np.copyto(dst, src), runs=RUNS)
    fresh = timed(lambda: src.copy(), runs=RUNS)
    return {"numpy_copy_median_s": warm["median_s"], "numpy_copy_fresh_median_s": fresh["median_s"]}


@benchmark("reconstruct_full_scan")
def reconstruct_full_scan() -> dict:
    import numba

    from spectralgrasp.cube.reconstruct import reconstruct

    scan = synthetic_scan()
    cube = reconstruct(scan, bands=BANDS)  # JIT warm-up (compiled once, then cached on disk)
    stats = timed(lambda: reconstruct(scan, bands=BANDS), runs=RUNS)
    out_bytes = cube.reflectance.nbytes
    base = _copy_baselines(cube.reflectance.shape)
    h, w, b = cube.shape
    return {
        **stats,
        "frames": scan.n_frames,
        "frame_shape": [scan.n_bands, scan.width],
        "cube_shape": [h, w, b],
        "pixels": h * w,
        "bytes": out_bytes,
        "white": "sweep (32 bins)",
        "threads": numba.get_num_threads(),
        **base,
        "ratio_to_numpy_copy": stats["median_s"] / base["numpy_copy_median_s"],
        "ratio_to_numpy_copy_fresh": stats["median_s"] / base["numpy_copy_fresh_median_s"],
        "target_s": 0.5,
    }


@benchmark("reconstruct_streaming")
def reconstruct_streaming() -> dict:
    from spectralgrasp.cube.reconstruct import StreamingReconstructor
    from spectralgrasp.devices.acquisition import AcquisitionConfig

    scan = synthetic_scan()
    g = scan.geometry
    rec = StreamingReconstructor(
        g,
        scan.wavelength_nm,
        scan.dark,
        scan.white,
        scan.saturation_dn,
        white_motor_angle_rad=scan.white_motor_angle_rad,
        capacity=scan.n_frames,
    )
    per_frame: list[float] = []
    sweep_times: list[float] = []
    for run in range(RUNS + 1):  # the first sweep warms up
        rec.reset()
        t_sweep = time.perf_counter()
        for k in range(scan.n_frames):
            t0 = time.perf_counter()
            rec.push(scan.frames[k], float(scan.motor_angle_rad[k]), float(scan.timestamp_s[k]))
            if run:
                per_frame.append(time.perf_counter() - t0)
        if run:
            sweep_times.append(time.perf_counter() - t_sweep)
    fin = timed(lambda: rec.finalize(bands=BANDS), runs=RUNS)
    push_median = statistics.median(per_frame)
    line_rate = AcquisitionConfig().line_rate_hz(g)
    lines_per_s = 1.0 / push_median
    return {
        "median_s": push_median,  # per pushed frame
        "min_s": min(per_frame),
        "max_s": max(per_frame),
        "runs": len(per_frame),
        "unit": "seconds per pushed frame",
        "frames": scan.n_frames,
        "pixels": g.rows * g.width_px,
        "bytes": scan.frames[0].nbytes,
        "sweep_push_median_s": statistics.median(sweep_times),
        "lines_per_s": lines_per_s,
        "camera_line_rate_hz": line_rate,
        "ratio_to_line_rate": lines_per_s / line_rate,
        "push_p99_s": float(np.percentile(per_frame, 99)),
        "finalize_median_s": fin["median_s"],
        "finalize_min_s": fin["min_s"],
        "target_push_s": 1.0 / (10.0 * line_rate) if math.isfinite(line_rate) else None,
    }
