"""YOLO11 as the recognition experiment's RGB detector: trained from scratch here, measured, scored.

The paper's RGB baseline is Ultralytics YOLO11. Ultralytics is AGPL-3.0 and no pretrained weights
can be had on this machine, so it is not a dependency of SpectralGrasp (MIT): this tool runs it from
a separate environment the user makes, and trains it from scratch (`yolo11n-seg.yaml`, random
initial weights) on RGB renders of simulated scenes. Four steps, two environments:

    uv run python studies/yolo_rgb_baseline.py export OUT [--train-scenes 48] [--test-scenes 10] [--seed 0]
    uv venv /tmp/yv && uv pip install --python /tmp/yv/bin/python ultralytics
    /tmp/yv/bin/python studies/yolo_rgb_baseline.py train OUT [--epochs 60] [--imgsz 512] [--batch 8] [--threads 2]
    /tmp/yv/bin/python studies/yolo_rgb_baseline.py predict OUT
    uv run python studies/yolo_rgb_baseline.py score OUT [--json out.json]

With the defaults: export 47 s, training 24.7 min (24 s per epoch), 0.14 s per image to predict, on
the 2-core machine (figures: docs/perception-scene.md).

* export: scenes planned as `experiment recognition` plans them (the sample pool and by-sample
  split of `dataset make --seed SEED`; training samples in training scenes, test samples in new
  test scenes, discrete and cluttered alternating), each rendered by the simulated RGB camera on
  the full sensor's grid (datasets/make.py: render_rgb_on_grid). Written in YOLO's segmentation
  format: images/{train,val}/NAME.png and labels/{train,val}/NAME.txt (one line per visible piece:
  fibre class, then its outline polygon in normalised x y), data.yaml; the test scenes'
  ground truth (instance image, classes, counted pieces) in OUT/truth/NAME.npz. No PRISM scan
  is simulated (only the RGB picture is needed); one cube is reconstructed once for the grid.
  YOLO's "val" folder holds the test scenes: its per-epoch printout only; predict uses the last
  epoch's weights (last.pt, not YOLO's best.pt, which it picks on that folder), so nothing is
  chosen on the test scenes, and nothing here is tuned.
* train: `YOLO("yolo11n-seg.yaml").train(...)` on the CPU, plots off (they would try to download
  a font), torch capped at --threads; wall time per epoch is recorded in OUT/train.json.
* predict: every test image through the trained weights -> OUT/pred/NAME.npz (instance label
  image painted largest-first so smaller masks win, class and confidence per instance).
* score: objects matched to ground-truth pieces at IoU >= 0.5 with `experiments.recognition.match`
  (pieces under MIN_VISIBLE_MM2 visible not counted), per layout: instance precision / recall,
  mean IoU, object accuracy (correct fibre among matched pieces).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))  # the project beside this tool (its own venv need not install it)

from spectralgrasp.util_io import write_json  # noqa: E402  (stdlib only: atomic JSON writes)


def _export(out: Path, n_train: int, n_test: int, seed: int) -> None:
    import cv2

    from spectralgrasp.bench.scene import scene_cube
    from spectralgrasp.datasets.make import render_rgb_on_grid, scene_samples
    from spectralgrasp.experiments.recognition import MIN_VISIBLE_MM2, Setup, make_plan, target_lut
    from spectralgrasp.world import materials
    from spectralgrasp.world.scenes import SceneConfig, make_scene

    cube, _ = scene_cube(0, "discrete")  # only for the full sensor's metric grid
    x_mm, y_mm = cube.x_mm, cube.y_mm
    del cube
    half = lambda n: {"discrete": (n + 1) // 2, "cluttered": n // 2}  # noqa: E731
    plan = make_plan(Setup(train_scenes=half(n_train), test_scenes=half(n_test), quick=False, seed=seed))
    config = SceneConfig()
    # the classes are the fibres, in the order the experiment finds them (the dye is a nuisance)
    names = tuple(dict.fromkeys(materials.CLASS_NAMES[s.class_id].split("/")[0] for s in plan.samples.values()))
    lut = target_lut(names)
    for d in ("images/train", "images/val", "labels/train", "labels/val", "truth"):
        (out / d).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for i in range(len(plan.scene_seeds)):
        split, lay, s = plan.scene_splits[i], plan.scene_layouts[i], plan.scene_seeds[i]
        scene = make_scene(seed=s, layout=lay, samples=scene_samples(plan, i, config), config=config)
        gt = scene.ground_truth(x_mm, y_mm)
        rgb = render_rgb_on_grid(scene, x_mm, y_mm, s)
        name = f"{split}_{i:03d}_{lay}"
        h, w = gt.instance_id.shape
        lines = []
        for k in range(len(scene.pieces)):
            m = (gt.instance_id == k).astype(np.uint8)
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            for c in contours:
                if cv2.contourArea(c) < 20:
                    continue
                pts = c[:, 0, :].astype(np.float64) / [w, h]
                lines.append(" ".join([str(int(lut[gt.instance_class[k]]))] + [f"{v:.5f}" for v in pts.ravel()]))
        sub = "train" if split == "train" else "val"
        if split != "train":
            counted = gt.visible_area_mm2 >= MIN_VISIBLE_MM2
            np.savez_compressed(
                out / "truth" / f"{name}.npz",
                instance=gt.instance_id,
                classes=lut[gt.instance_class],
                counted=counted,
                layout=lay,
            )
        cv2.imwrite(str(out / "images" / sub / f"{name}.png"), rgb[..., ::-1])  # OpenCV writes BGR
        (out / "labels" / sub / f"{name}.txt").write_text("\n".join(lines) + "\n")
        print(f"{name}: {len(lines)} outlines, {time.perf_counter() - t0:.0f} s", flush=True)
    (out / "data.yaml").write_text(
        f"path: {out.resolve()}\ntrain: images/train\nval: images/val\n"
        f"names:\n" + "".join(f"  {k}: {n}\n" for k, n in enumerate(names))
    )
    write_json(
        out / "export.json",
        {
            "seed": seed,
            "train_scenes": n_train,
            "test_scenes": n_test,
            "export_s": time.perf_counter() - t0,
            "grid": [int(y_mm.size), int(x_mm.size)],
        },
    )


def _train(out: Path, epochs: int, imgsz: int, threads: int, batch: int) -> None:
    import torch
    from ultralytics import YOLO

    torch.set_num_threads(threads)
    model = YOLO("yolo11n-seg.yaml")  # architecture only: random initial weights, nothing downloaded
    stamps: list[float] = []
    model.add_callback("on_train_epoch_end", lambda trainer: stamps.append(time.perf_counter()))
    t0 = time.perf_counter()
    model.train(
        data=str(out / "data.yaml"),
        epochs=epochs,
        imgsz=imgsz,
        batch=batch,
        device="cpu",
        workers=0,
        plots=False,
        amp=False,
        pretrained=False,
        project=str(out / "runs"),
        name="train",
        exist_ok=True,
        seed=0,
        deterministic=True,
        verbose=False,
    )
    wall = time.perf_counter() - t0
    per_epoch = np.diff([t0] + stamps).tolist()
    write_json(
        out / "train.json",
        {
            "epochs": epochs,
            "imgsz": imgsz,
            "batch": batch,
            "threads": threads,
            "train_s": wall,
            "epoch_s": per_epoch,
            "weights": str(out / "runs/train/weights/last.pt"),
        },
    )
    print(f"trained {epochs} epochs in {wall:.0f} s ({np.median(per_epoch):.1f} s per epoch)")


def _predict(out: Path, imgsz: int) -> None:
    from ultralytics import YOLO

    model = YOLO(str(out / "runs/train/weights/last.pt"))  # not best.pt: chosen on the test scenes
    (out / "pred").mkdir(exist_ok=True)
    times = []
    for img in sorted((out / "images/val").glob("*.png")):
        t0 = time.perf_counter()
        r = model.predict(str(img), imgsz=imgsz, device="cpu", verbose=False, retina_masks=True, conf=0.25)[0]
        times.append(time.perf_counter() - t0)
        h, w = r.orig_shape
        labels = np.zeros((h, w), np.int32)
        cls, conf = [], []
        if r.masks is not None and len(r.masks):
            masks = r.masks.data.numpy().astype(bool)
            order = np.argsort([-m.sum() for m in masks])  # largest first: smaller masks paint over
            for k, j in enumerate(order, start=1):
                labels[masks[j]] = k
                cls.append(int(r.boxes.cls[j]))
                conf.append(float(r.boxes.conf[j]))
        np.savez_compressed(
            out / "pred" / f"{img.stem}.npz", labels=labels, classes=np.array(cls, np.int64), confidence=np.array(conf)
        )
    write_json(
        out / "predict.json", {"images": len(times), "predict_s_median": float(np.median(times)) if times else None}
    )


def _score(out: Path, json_out: Path | None) -> None:
    from spectralgrasp.experiments.recognition import match

    res: dict = {}
    for f in sorted((out / "truth").glob("*.npz")):
        t = np.load(f)
        p = np.load(out / "pred" / f.name)
        pairs = match(p["labels"], t["instance"], t["counted"])
        lay = str(t["layout"])
        r = res.setdefault(lay, {"objects": 0, "pieces": 0, "matched": 0, "correct": 0, "iou": [], "images": 0})
        r["images"] += 1
        r["objects"] += int(p["labels"].max())
        r["pieces"] += int(t["counted"].sum())
        r["matched"] += len(pairs)
        r["correct"] += sum(int(p["classes"][o - 1] == t["classes"][g]) for o, g, _ in pairs)
        r["iou"] += [iou for _, _, iou in pairs]
    summary = {}
    for lay, r in res.items():
        summary[lay] = {
            "instance_precision": r["matched"] / max(r["objects"], 1),
            "instance_recall": r["matched"] / max(r["pieces"], 1),
            "mean_iou": float(np.mean(r["iou"])) if r["iou"] else None,
            "object_accuracy": r["correct"] / max(r["matched"], 1),
            "n_matched": r["matched"],
            "n_pieces": r["pieces"],
            "images": r["images"],
        }
    for name in ("export.json", "train.json", "predict.json"):
        if (out / name).exists():
            summary[name[:-5]] = json.loads((out / name).read_text())
    print(json.dumps(summary, indent=1))
    if json_out:
        write_json(json_out, summary)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export")
    e.add_argument("out", type=Path)
    e.add_argument("--train-scenes", type=int, default=48)
    e.add_argument("--test-scenes", type=int, default=10)
    e.add_argument("--seed", type=int, default=0)
    t = sub.add_parser("train")
    t.add_argument("out", type=Path)
    t.add_argument("--epochs", type=int, default=60)
    t.add_argument("--imgsz", type=int, default=512)
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--batch", type=int, default=8)
    p = sub.add_parser("predict")
    p.add_argument("out", type=Path)
    p.add_argument("--imgsz", type=int, default=512)
    s = sub.add_parser("score")
    s.add_argument("out", type=Path)
    s.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    if a.cmd == "export":
        _export(a.out, a.train_scenes, a.test_scenes, a.seed)
    elif a.cmd == "train":
        _train(a.out, a.epochs, a.imgsz, a.threads, a.batch)
    elif a.cmd == "predict":
        _predict(a.out, a.imgsz)
    else:
        _score(a.out, a.json)


if __name__ == "__main__":
    main()
