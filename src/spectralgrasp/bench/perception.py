"""Benchmarks `classifier_throughput` and `train_textile_model`.

* `classifier_throughput`: the shipped default model (ours) over every valid pixel of one full-size
  871 x 512 x 448 corrected cube (a simulated textile scene, generated before timing), MNF
  included, through each runtime (numba: the compiled network after ONNX Runtime's MNF; ONNX
  Runtime; torch), 2 threads each. `pixels_per_s` is the default runtime's figure; every
  runtime's figure and the MNF's share are beside it. Target >= 2 Mpx/s (issue 6); the paper:
  ~21 kpx/s on an RTX 4090 (871 x 512 px in 21.0 s).
* `train_textile_model`: training our model on the standard simulated dataset (made once into
  the cache folder and reused; generation is not timed), MNF fit and pixel gathering included.
  One run. Target <= 10 minutes on 2 cores (the paper: 1.41 h on a GPU).
"""

from __future__ import annotations

import time
from typing import Any

from spectralgrasp.bench import benchmark, timed

TARGET_PIXELS_PER_S = 2e6
TARGET_TRAIN_S = 600.0


def _full_cube(seed: int = 11):
    from spectralgrasp.datasets.make import image_scene
    from spectralgrasp.world.scenes import make_scene

    cube, _, _ = image_scene(make_scene(seed=seed, layout="cluttered"), seed)
    return cube


@benchmark("classifier_throughput")
def classifier_throughput(runs: int = 3) -> dict[str, Any]:
    import torch

    from spectralgrasp.perception.classify import DEFAULT_RUNTIME, load_classifier, mnf_features

    torch.set_num_threads(2)
    cube = _full_cube()
    n = int(cube.valid.sum())
    out: dict[str, Any] = {}
    default = load_classifier(runtime=DEFAULT_RUNTIME, threads=2).runtime  # what "auto" resolves to
    for runtime in ("numba", "onnx", "torch"):
        clf = load_classifier(runtime=runtime, threads=2)
        clf.predict_proba(cube)  # compile / warm up outside the timing (timed() warms up once more)
        c0 = time.process_time()
        t = timed(lambda: clf.predict_proba(cube), runs=runs)
        # CPU seconds of this process per run (all threads): on a shared machine the wall time
        # mostly measures the other processes; CPU time is what the classification itself costs.
        cpu_s = (time.process_time() - c0) / (runs + 1)
        out[runtime] = dict(t, pixels_per_s=n / t["median_s"], cpu_s=cpu_s)
    mnf = load_classifier(threads=2).mnf
    t_mnf = timed(lambda: mnf_features(cube.reflectance, cube.valid, mnf), runs=runs)
    best = out[default]
    per_runtime = {f"{r}_{k}": out[r][k] for r in out for k in ("pixels_per_s", "median_s", "cpu_s")}
    return {
        "median_s": best["median_s"],
        "min_s": best["min_s"],
        "max_s": best["max_s"],
        "runs": runs,
        "pixels": n,
        "cube_shape": list(cube.shape),
        "pixels_per_s": best["pixels_per_s"],
        "runtime": default,
        "threads": 2,
        **per_runtime,
        "pixels_per_cpu_s": n / best["cpu_s"],
        "mnf_median_s": t_mnf["median_s"],
        "mnf_components": mnf.n_components,
        "target_pixels_per_s": TARGET_PIXELS_PER_S,
        "meets_target": best["pixels_per_s"] >= TARGET_PIXELS_PER_S,
        "paper_pixels_per_s": 871 * 512 / 21.0,
    }


@benchmark("train_textile_model")
def train_textile_model() -> dict[str, Any]:
    import torch

    from spectralgrasp.experiments.classifiers import standard_dataset
    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import TrainConfig, train_model

    folder = standard_dataset(None, quick=False)  # made once, not timed
    torch.set_num_threads(1)  # the model is too small to gain from more threads
    t0 = time.perf_counter()
    source = open_source(folder)
    res = train_model(source, TrainConfig(model="ours", seed=0), evaluate_test=False)
    dt = time.perf_counter() - t0
    return {
        "median_s": dt,
        "min_s": dt,
        "max_s": dt,
        "runs": 1,
        "dataset": str(folder),
        "pixels": res.pools["train"],
        "mnf_s": res.mnf_s,
        "pool_s": res.pool_s,
        "fit_s": res.fit.train_s,
        "epochs_run": sum(1 for h in res.fit.history if h["phase"] == "train"),
        "best_val_aa": res.fit.best_val_aa,
        "torch_threads": 1,
        "target_s": TARGET_TRAIN_S,
        "meets_target": dt <= TARGET_TRAIN_S,
        "paper_s": 1.41 * 3600,
    }
