"""The classifier comparison's models scored on many more unseen physical samples than its test split.

`spectralgrasp experiment classifiers --new-samples NEW` gives the OAs and the intervals over samples
in the experiment's own run; this tool, the study that led to that flag, adds the paired intervals
over pieces beside those over samples, and each model's best validation AA.

    uv run --frozen spectralgrasp dataset make --out NEW --scenes 10 --seed 7 --no-rgb
    uv run --frozen python studies/classifier_new_samples.py --new NEW [--json out.json]

`experiment classifiers` tests on the standard dataset's test split: 3 physical samples per class
(12 in all). Pixels of one piece are not independent, so its per-pixel confidence interval says
little about a gap between two models: which pieces happen to be in the test split matters more.
This tool trains the models as the experiment does (the standard dataset, one MNF fitted once on
its training pixels, default TrainConfig, seed 0) and scores each on **every labelled pixel of a
second dataset made with another seed** (all its splits: every sample of it is new to the models,
11 per class for 10 scenes). Per model: OA and AA, and against ours a paired bootstrap of the OA
difference (the same resampled units for both models) over pieces and over physical samples (the
pieces of one sample share its material draw, so the sample is the honest unit). The standard dataset's own test
split is not read.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

MODELS = ("ours", "hu2015", "boulch2017", "li2017", "mei2019")


def piece_counts(images, mnf, run, n_classes: int, input_kind: str, patch_px: int):
    """({"<image>/<piece>": [correct, total]}, confusion) over every labelled pixel of `images`."""
    import numpy as np

    from spectralgrasp.perception.classify import predict_features
    from spectralgrasp.perception.train import image_features

    out, conf = {}, np.zeros((n_classes, n_classes), np.int64)
    for im in images:
        feats = image_features(im, mnf, 32)
        lab = im.targets >= 0
        truth = im.targets[lab].astype(np.int64)
        pred = np.argmax(predict_features(feats, lab, run, n_classes, input_kind, patch_px)[lab], axis=1)
        np.add.at(conf, (truth, pred), 1)
        piece = im.instances[lab]
        for q in np.unique(piece):
            sel = piece == q
            out[f"{im.name}/{int(q)}"] = [int((pred[sel] == truth[sel]).sum()), int(sel.sum())]
        del feats
    return out, conf


def by_sample(counts: dict, images) -> dict:
    """Piece counts summed per physical sample (a sample is cut into several pieces, which share its
    material draw: the sample, not the piece, is the independent unit). `images`: the LabelledImages
    the counts were taken on (their `samples` name each instance's sample)."""
    sample = {f"{im.name}/{q}": s for im in images for q, s in enumerate(im.samples)}
    out: dict = {}
    for key, (ok, tot) in counts.items():
        c = out.setdefault(sample[key], [0, 0])
        c[0] += ok
        c[1] += tot
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache/spectralgrasp/standard-10-seed0")
    ap.add_argument("--new", type=Path, required=True, help="a dataset of other samples (dataset make --seed S)")
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()

    import torch

    from spectralgrasp.experiments.classifiers import new_sample_images, samples_of
    from spectralgrasp.perception.models import get_spec
    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import (
        TrainConfig,
        _accuracy_stats,
        fit_source_mnf,
        paired_sample_bootstrap_ci,
        torch_run,
        train_model,
    )

    torch.set_num_threads(1)
    src = open_source(a.data)
    new_images = new_sample_images(src, a.data, a.new)  # same classes and bands, no sample shared
    mnf = fit_source_mnf(src, TrainConfig())
    rows, counts = {}, {}
    for name in a.models.split(","):
        t0 = time.perf_counter()
        res = train_model(src, TrainConfig(model=name), mnf=mnf, evaluate_test=False)
        spec = get_spec(name)
        t1 = time.perf_counter()
        counts[name], conf = piece_counts(
            new_images, mnf, torch_run(res.model), len(src.labels), spec.input, spec.patch_px
        )
        st = _accuracy_stats(conf)
        samples = by_sample(counts[name], new_images)
        rows[name] = {
            "oa": round(st["oa"], 4),
            "aa": round(st["aa"], 4),
            "best_val_aa": round(res.fit.best_val_aa, 4),
            "pieces": len(counts[name]),
            "samples": len(samples),
            "pixels": int(conf.sum()),
            "train_s": round(t1 - t0, 1),
            "score_s": round(time.perf_counter() - t1, 1),
        }
        if name != "ours" and "ours" in counts:
            rows[name]["oa_minus_ours_ci95_by_piece"] = paired_sample_bootstrap_ci(counts["ours"], counts[name])
            rows[name]["oa_minus_ours_ci95_by_sample"] = paired_sample_bootstrap_ci(
                by_sample(counts["ours"], new_images), samples
            )
        print(name, rows[name], flush=True)
        rows[name]["piece_counts"] = counts[name]
    out = {
        "train_data": str(a.data),
        "new_data": str(a.new),
        "mnf_components": mnf.n_components,
        "new_samples": len(samples_of(a.new)),
        "samples_shared_with_training_data": 0,
        "models": rows,
    }
    if a.json:
        from spectralgrasp.util_io import write_json

        write_json(a.json, out)


if __name__ == "__main__":
    main()
