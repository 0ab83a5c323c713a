"""Which object model for black cloth: the study behind the shipped one (docs/perception-scene.md).

    uv run --frozen python studies/piece_model_study.py --train TRAIN.npz --test TEST.npz [--test ...]
        [--sizes 12,24,48,96,192] [--json out.json]

Piece sets from `spectralgrasp dataset pieces` (one mean reflectance per piece, new physical
samples per seed). On every test set, for pieces of each dye:

* `mnf_per_fibre`: the shipped network's MNF applied to the mean reflectance (MNF is linear, so
  this is the mean of the pixels' MNF features), one discriminant class per fibre: the object model
  `spectralgrasp train` fits;
* `log_per_fibre`: one discriminant on the log mean reflectance, one class per fibre, covariance
  pooled over all dyes;
* `dye_gated`: the shipped kind (perception/object_model.py), fitted on the first N training
  samples of every (fibre, dye) class for each N in --sizes (the learning curve).

Figures: share right, confident (>= the object stage's 0.6) and wrong, abstained (< 0.6).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def _score(prob: np.ndarray, y: np.ndarray, dye: np.ndarray, min_conf: float) -> dict:
    right, sure = prob.argmax(1) == y, prob.max(1) >= min_conf
    out = {}
    for d in sorted(set(dye.tolist())):
        m = dye == d
        out[d] = {
            "pieces": int(m.sum()),
            "right": float(right[m].mean()),
            "confident_wrong": int(np.sum(~right[m] & sure[m])),
            "abstained": int(np.sum(~sure[m])),
        }
    return out


def study(train_path: Path, test_paths: list[Path], sizes: list[int]) -> dict:
    from spectralgrasp.datasets.pieces import read_pieces
    from spectralgrasp.perception.classify import load_classifier
    from spectralgrasp.perception.object_model import fit_object_model
    from spectralgrasp.perception.objects import ObjectConfig
    from spectralgrasp.perception.train_objects import fit_pieces

    min_conf = ObjectConfig().min_confidence
    shipped = load_classifier(None)
    mnf, labels = shipped.mnf, tuple(shipped.labels)
    train = read_pieces(train_path)
    train = train.select(np.isin(train.fibre, labels))
    y = np.array([labels.index(f) for f in train.fibre])
    models = {
        "mnf_per_fibre": (lambda r: mnf.apply(r), fit_object_model(mnf.apply(train.mean_reflectance), y, labels)),
        "log_per_fibre": (lambda r: r, fit_object_model(train.mean_reflectance, y, labels, input="log_reflectance")),
    }
    # the learning curve: the first n samples of every (fibre, dye) class, in the set's order
    cls = np.array([f"{f}/{d}" for f, d in zip(train.fibre, train.dye)])
    rank = np.zeros(len(train), int)
    for c in np.unique(cls):
        rank[cls == c] = np.arange(np.sum(cls == c))
    for n in sizes:
        if n <= rank.max() + 1:
            models[f"dye_gated_{n}_per_class"] = (lambda r: r, fit_pieces(train.select(rank < n), labels))
    out = {"train": {"path": str(train_path), "source": train.source, "pieces": len(train)}, "tests": {}}
    for tp in test_paths:
        test = read_pieces(tp)
        keep = np.isin(test.fibre, labels)
        test = test.select(keep)
        yt = np.array([labels.index(f) for f in test.fibre])
        res = {
            name: _score(m.predict_proba(f(test.mean_reflectance)), yt, test.dye, min_conf)
            for name, (f, m) in models.items()
        }
        out["tests"][str(tp)] = {"source": test.source, "pieces": len(test), "models": res}
        print(json.dumps({str(tp): res}, indent=1), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", type=Path, required=True)
    ap.add_argument("--test", type=Path, action="append", required=True)
    ap.add_argument("--sizes", default="12,24,48,96,192")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    res = study(a.train, a.test, [int(v) for v in a.sizes.split(",")])
    if a.json:
        from spectralgrasp.util_io import write_json

        write_json(a.json, res)


if __name__ == "__main__":
    main()
