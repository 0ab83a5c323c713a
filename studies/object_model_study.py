"""Why the default model labels a piece from its mean spectrum: the study behind that choice.

    uv run --frozen python studies/object_model_study.py [--data DATASET] [--model DIR ...] [--json out.json]

For the pieces of a dataset's validation and test scenes (physical samples no model saw; pieces with
>= MIN_INTERIOR_PX interior pixels, as the object model is fitted), per dye (black vs the others):

* `votes`: each model's pixel probabilities averaged over the piece's interior, argmax (what the
  object stage did before perception/object_model.py);
* `lda_k`: a linear discriminant (perception.object_model.fit_object_model) on the mean of the first
  k MNF features, fitted on the training scenes' pieces, for k in --components.

Figures: docs/perception-classifiers.md ("The default models"). Reads every validation / test cube
of the dataset once per model (a few minutes for the 36-scene training dataset).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def _scene_pieces(ds: Path, scene: dict, clf, labels: tuple[str, ...]):
    """(mean features (n, k), mean pixel probabilities (n, C), class (n,), is_black (n,)) of the
    scene's pieces, over their interiors exactly as training takes them (object_model.piece_means)."""
    from spectralgrasp.cube.cubefile import read_cube
    from spectralgrasp.datasets.interiors import piece_means
    from spectralgrasp.datasets.make import read_labels

    cube = read_cube(ds / scene["files"]["cube"])
    lab = read_labels(ds / scene["files"]["labels"])
    fg = cube.valid & (lab.instance_id >= 0)
    feats = np.zeros(fg.shape + (clf.mnf.n_components,), np.float32)
    probs = clf.predict_array(cube.reflectance, fg, features_out=feats)
    # per-pixel fibre and "is black" maps of the labelled pieces; the same pieces pass piece_means'
    # size test in every call, so the rows line up
    fibre, black = np.full(fg.shape, -1, np.int16), np.full(fg.shape, -1, np.int16)
    for i in range(len(lab.instances["sample_id"])):
        if lab.instances["fibre"][i] in labels:
            m = fg & (lab.instance_id == int(lab.instances["instance_id"][i]))
            fibre[m] = labels.index(lab.instances["fibre"][i])
            black[m] = int(lab.instances["dye"][i] == "black")
    f, y = piece_means(feats, lab.instance_id, fibre)
    p, _ = piece_means(probs, lab.instance_id, fibre)
    _, b = piece_means(feats, lab.instance_id, black)
    return list(f), list(p), list(y), list(b.astype(bool))


def study(data: Path, models: list[str | None], components: list[int]) -> dict:
    from spectralgrasp.datasets.make import read_manifest
    from spectralgrasp.perception.classify import load_classifier
    from spectralgrasp.perception.object_model import fit_object_model

    m = read_manifest(data)
    out: dict = {"data": str(data), "models": {}}
    for model in models:
        clf = load_classifier(model, threads=2)
        labels = tuple(clf.labels)
        rows: dict[str, list] = {}
        for s in m["scenes"]:
            f, p, y, b = _scene_pieces(data, s, clf, labels)
            r = rows.setdefault(s["split"], [[], [], [], []])
            for acc, new in zip(r, (f, p, y, b)):
                acc.extend(new)
        arr = {k: [np.asarray(v) for v in r] for k, r in rows.items()}
        res: dict = {"mnf_components": clf.mnf.n_components}

        def score(pred: np.ndarray, y: np.ndarray, black: np.ndarray) -> dict:
            right = pred == y
            return {
                "black": float(right[black].mean()) if black.any() else None,
                "n_black": int(black.sum()),
                "other": float(right[~black].mean()) if (~black).any() else None,
                "n_other": int((~black).sum()),
            }

        for split in ("validation", "test"):
            if split not in arr:
                continue
            f, p, y, b = arr[split]
            res.setdefault(split, {})["votes"] = score(p.argmax(1), y, b)
            ftr, _, ytr, _ = arr["train"]
            for k in components:
                if k <= f.shape[1]:
                    lda = fit_object_model(ftr[:, :k], ytr, labels)
                    res[split][f"lda_{k}"] = score(lda.predict_proba(f[:, :k]).argmax(1), y, b)
        out["models"][str(model or "shipped default")] = res
        print(json.dumps({str(model or "shipped default"): res}, indent=1), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache/spectralgrasp/train-36-seed1")
    ap.add_argument("--model", action="append", default=None, help="model dir (repeat); default: the shipped one")
    ap.add_argument("--components", default="14,20,30")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    res = study(a.data, a.model or [None], [int(v) for v in a.components.split(",")])
    if a.json:
        from spectralgrasp.util_io import write_json

        write_json(a.json, res)


if __name__ == "__main__":
    main()
