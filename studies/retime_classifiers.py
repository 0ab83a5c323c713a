"""Re-time the inference of an `experiment classifiers` run's saved models with today's code.

    uv run --frozen python studies/retime_classifiers.py RUN_models/ [--data DATASET] [--rounds 3] [--json out.json]

`experiment classifiers --json X.json` keeps the models it trained in `X_models/<name>/`. Training
takes most of that hour; inference is what later code changes speed up (streamed `classify`, the
folded `ours`). This re-exports each saved network to ONNX with the current inference form
(`ModelSpec.for_inference`), checks it gives the saved ONNX's probabilities, and times `classify` on
the same image the experiment times (its first test image, every valid pixel, MNF included, ONNX
Runtime, 2 threads) -- the models in turn, `--rounds` times, medians reported -- so the ratios come
from one run on one machine. Accuracy is not touched (the weights are the saved ones).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def _reexported(src: Path, tmp: Path) -> Path:
    from spectralgrasp.perception.modeldir import ModelDir, export_onnx
    from spectralgrasp.perception.models import get_spec

    dst = tmp / src.name
    shutil.copytree(src, dst)
    md = ModelDir.load(dst)
    export_onnx(
        get_spec(md.config["model"]).for_inference(md.torch_model(), md.mnf.n_components),
        dst / "model.onnx",
        md.input_shape(),
    )
    return dst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models_dir", type=Path)
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache/spectralgrasp/standard-10-seed0")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()

    import torch

    from spectralgrasp.experiments.classifiers import timing_image
    from spectralgrasp.perception.classify import Classifier
    from spectralgrasp.perception.modeldir import ModelDir
    from spectralgrasp.perception.pixels import open_source

    torch.set_num_threads(2)
    spectra, mask, image = timing_image(open_source(a.data))
    names = sorted(p.name for p in a.models_dir.iterdir() if (p / "config.json").exists())
    clfs, check = {}, {}
    with tempfile.TemporaryDirectory() as t:
        for n in names:
            saved = Classifier(ModelDir.load(a.models_dir / n), "onnx", threads=2)
            clfs[n] = Classifier(ModelDir.load(_reexported(a.models_dir / n, Path(t))), "onnx", threads=2)
            rows = slice(0, 32)
            p0 = saved.predict_array(spectra[rows], mask[rows])
            p1 = clfs[n].predict_array(spectra[rows], mask[rows])
            check[n] = float(np.nanmax(np.abs(p0 - p1)))
            clfs[n].predict_array(spectra[:64], mask[:64])  # warm-up
        times: dict[str, list[float]] = {n: [] for n in names}
        for r in range(a.rounds):
            for n in names:
                t0 = time.perf_counter()
                clfs[n].predict_array(spectra, mask)
                times[n].append(time.perf_counter() - t0)
            print(f"round {r + 1}: " + ", ".join(f"{n} {times[n][-1]:.2f} s" for n in names), flush=True)
    med = {n: statistics.median(v) for n, v in times.items()}
    out = {
        "models_dir": str(a.models_dir),
        "image": image,
        "pixels": int(mask.sum()),
        "bands": int(spectra.shape[2]),
        "machine": {"cpu": platform.processor() or platform.machine(), "threads": 2, "runtime": "onnx"},
        "infer_s_per_image": med,
        "runs": times,
        "max_abs_probability_change_vs_saved_onnx": check,
        "pixels_per_s": {n: mask.sum() / v for n, v in med.items()},
    }
    if "ours" in med and "li2017" in med:
        out["li2017_over_ours_inference_time"] = med["li2017"] / med["ours"]
    print(json.dumps({k: v for k, v in out.items() if k != "runs"}, indent=1, default=float))
    if a.json:
        from spectralgrasp.util_io import write_json

        write_json(a.json, json.loads(json.dumps(out, default=float)))


if __name__ == "__main__":
    main()
