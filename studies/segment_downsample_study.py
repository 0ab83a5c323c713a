"""Coarse-to-fine segmentation against the full-resolution one, on labelled dataset scenes.

    uv run --frozen python studies/segment_downsample_study.py [--data DATASET] [--split train] [--scenes 8]

For each scene: the default segmenter (perception/segment.py) with downsample 1 and 2, its CPU time
(`time.process_time`) and its instances against the ground truth (experiments.recognition.match:
IoU >= 0.5, pieces with >= 100 mm^2 visible counted): precision, recall, mean IoU of the matches.
Figures: docs/perception-scene.md (Segmentation).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def main() -> None:
    from spectralgrasp.cube.cubefile import read_cube
    from spectralgrasp.datasets.make import read_labels, read_manifest
    from spectralgrasp.experiments.recognition import match
    from spectralgrasp.perception.segment import SpectralSegmenter, SpectralSegmenterConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache/spectralgrasp/train-36-seed1")
    ap.add_argument("--split", default="train")
    ap.add_argument("--scenes", type=int, default=8)
    a = ap.parse_args()
    m = read_manifest(a.data)
    res: dict[int, list] = {1: [], 2: []}
    for s in [s for s in m["scenes"] if s["split"] == a.split][: a.scenes]:
        cube = read_cube(a.data / s["files"]["cube"])
        gt = read_labels(a.data / s["files"]["labels"]).instance_id
        dy, dx = (abs(v) for v in cube.pixel_mm)
        counted = np.bincount(gt[gt >= 0].ravel(), minlength=int(gt.max()) + 1) * dy * dx >= 100.0
        for k in res:
            seg = SpectralSegmenter(SpectralSegmenterConfig(downsample=k))
            t = time.process_time()
            labels = seg.segment(cube).labels
            dt = time.process_time() - t
            pairs = match(labels, gt, counted)
            row = {
                "scene": s["id"] if "id" in s else s["files"]["cube"].split("/")[0],
                "layout": s["layout"],
                "cpu_s": dt,
                "precision": len(pairs) / max(int(labels.max()), 1),
                "recall": len(pairs) / max(int(counted.sum()), 1),
                "mean_iou": float(np.mean([p[2] for p in pairs])) if pairs else 0.0,
            }
            res[k].append(row)
            print(json.dumps({"downsample": k, **row}), flush=True)
    for k, rows in res.items():
        print(
            json.dumps(
                {
                    "downsample": k,
                    "median_cpu_s": float(np.median([r["cpu_s"] for r in rows])),
                    **{f: float(np.mean([r[f] for r in rows])) for f in ("precision", "recall", "mean_iou")},
                }
            )
        )


if __name__ == "__main__":
    main()
