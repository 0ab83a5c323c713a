"""Benchmarks `perception_full_scene` and `decision_per_pick`.

`perception_full_scene`: `perception.pipeline.perceive` on a full-size corrected cube like the
demo's (871 x 512 x 448 float32, a cluttered textile scene through the simulated PRISM):
segmentation -> classification (with its band reduction) -> objects -> suction points ->
decision, per-stage medians in `stages_median_s`. Target (issue 7): median <= 0.5 s on the
2-core machine. The classifier is the model folder of `spectralgrasp bench --model DIR` when
given, else the shipped default model (MNF + 1-D CNN, the default runtime: numba for it, 2 threads); which
one ran, and its runtime, is in the entry. `classify_stride_2` repeats the run classifying one foreground pixel in two.

`decision_per_pick`: `perception.decide.decide` on that scene's objects (the choice of the next
pick from objects already found). Target <= 20 ms.
"""

from __future__ import annotations

import statistics
from typing import Any

from spectralgrasp.bench import OPTIONS, benchmark, timed

TARGET_FULL_S = 0.5
TARGET_DECISION_S = 0.020
_CACHE: dict[str, Any] = {}


def scene_cube(seed: int, layout: str):
    from spectralgrasp.cube.reconstruct import reconstruct
    from spectralgrasp.devices.sim_prism import simulate_scan
    from spectralgrasp.world.scenes import make_scene

    scene = make_scene(seed=seed, layout=layout)
    cube = reconstruct(simulate_scan(scene, seed=seed))
    return cube, scene.ground_truth(cube.x_mm, cube.y_mm)


def _setup() -> dict[str, Any]:
    if _CACHE:
        return _CACHE
    cube, _ = scene_cube(1, "cluttered")
    model_dir = OPTIONS.model_dir
    if model_dir is not None:
        from spectralgrasp.perception.model_io import load_model

        clf, kind = load_model(model_dir), f"model folder {model_dir}"
    else:
        from spectralgrasp.perception.classify import load_classifier

        clf = load_classifier(None, threads=2, n_bands=cube.reflectance.shape[2])
        kind = f"shipped default model (MNF + 1-D CNN, runtime {clf.runtime}, 2 threads)"
    _CACHE.update(cube=cube, classifier=clf, kind=kind)
    return _CACHE


@benchmark("perception_full_scene")
def perception_full_scene(runs: int = 5) -> dict[str, Any]:
    import torch

    from spectralgrasp.perception.pipeline import PerceptionConfig, perceive

    torch.set_num_threads(2)
    s = _setup()
    cube, clf = s["cube"], s["classifier"]
    stages: list[dict[str, float]] = []

    def once():
        stages.append(perceive(cube, clf).timings_s)

    out = timed(once, runs=runs, warmup=1)
    stages = stages[1:]
    h, w, b = cube.shape
    last = perceive(cube, clf)
    out.update(
        {
            "pixels": h * w,
            "bands": b,
            "cube_bytes": int(cube.reflectance.nbytes),
            "classified_pixels": int(sum(o.mask.sum() for o in last.objects)),
            "objects": len(last.objects),
            "classifier": s["kind"],
            "stages_median_s": {k: statistics.median(t[k] for t in stages) for k in stages[0]},
            "target_s": TARGET_FULL_S,
            "meets_target": out["median_s"] <= TARGET_FULL_S,
        }
    )
    sparse = PerceptionConfig(classify_stride=2)
    out["classify_stride_2"] = timed(lambda: perceive(cube, clf, config=sparse), runs=runs, warmup=1)
    return out


@benchmark("decision_per_pick")
def decision_per_pick(runs: int = 50) -> dict[str, Any]:
    from spectralgrasp.perception.decide import decide
    from spectralgrasp.perception.pipeline import perceive

    s = _setup()
    objects = perceive(s["cube"], s["classifier"]).objects
    out = timed(lambda: decide(objects), runs=runs, warmup=3)
    out.update(
        {"objects": len(objects), "target_s": TARGET_DECISION_S, "meets_target": out["median_s"] <= TARGET_DECISION_S}
    )
    return out


__all__ = ["perception_full_scene", "decision_per_pick"]
