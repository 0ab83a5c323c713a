"""Experiment 4: our pixel classifier against the four published ones and two classical references
(an RBF SVM and a random forest, perception/classical.py), same split, same machine, same run.

Every model gets the same MNF transform (fitted once on the training pixels, perception/mnf.py),
the same class-balanced pixel pools (perception/train.py, same seed), the same early-stopping rule
on the validation split, and is scored on every labelled pixel of the test split (by physical
sample for our datasets; the --split spec for a benchmark file). Reported per model:

  oa, aa, kappa       pixel overall / average accuracy and Cohen's kappa on the test split
  oa_ci95             Wilson interval over test pixels (treats pixels as independent: optimistic)
  oa_ci95_by_sample   (datasets) bootstrap interval over the test split's physical samples, the
                      independent unit; `test_samples` of them. In the summary,
                      `ours_minus_best_other`: paired bootstrap over the same samples of ours' OA
                      minus the best other model's (would another draw of samples keep the gap, or
                      the lead?)
  new_samples         (with --new-samples DATASET, repeatable) the same figures, and oa_ci95_by_sample,
                      on every labelled pixel of datasets of other physical samples (all their splits):
                      a larger test than the split's few dozen samples; pooled over the datasets, each
                      one's own figures under `per_dataset`; checked to share no sample with the
                      training data or with each other
  train_s             pixel gathering + training (early stopping included); the shared MNF fit is
                      `mnf_fit_s` at the top level
  infer_s_per_image   classifying every valid pixel of one test image, MNF included, through ONNX
                      Runtime for every model (the same engine for all), `threads` threads; median of
                      2 runs (1 with --quick)
  default_runtime,    the runtime `classify` uses for this model by default ("numba" for ours, whose
  infer_s_per_image_default_runtime   network runs as a compiled loop; "onnx" for the others) and
                      its time, measured the same way. In the summary,
                      `li2017_over_ours_inference_time` compares the ONNX Runtime times,
                      `..._default_runtimes` each model's default
  pixels_per_s        valid pixels of that image / infer_s_per_image
  params              trainable parameters

The networks see the MNF components (`features="mnf"`) or every band standardised ("bands"); the
classical models always see the standardised bands, tuned by a grid search on the training side only
(their `best_params`, `cv_aa`, `grid` and `train_pixels` are reported too). `scene=` names a public
labelled scene (datasets/public.py; real-data.md), `cube=` a labelled file of the user's.

Without --data, --cube or --scene it makes (or reuses) the standard simulated dataset in a cache folder:
what `spectralgrasp dataset make --scenes 10 --seed 0` makes (mixed discrete and cluttered
scenes, full-size 871 x 512 x 448 cubes, 6 / 2 / 2 scenes and 6 / 2 / 3 samples per class for
train / validation / test). --quick uses the quick sensor and small pools (a test of the
machinery, not a result).

The PNG puts the measured table beside the paper's (its times are for a GPU and its own data;
they are context, not targets).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.experiments.result import ExperimentResult
from spectralgrasp.util_io import atomic_path, write_json

PAPER = {  # the paper's Table (Comparative Experiments): training time, inference per image, accuracy
    "ours": {"train_h": 1.41, "infer_s": 21.0, "accuracy": 0.9802},
    "mei2019": {"train_h": 84.0, "infer_s": 785.0, "accuracy": 0.966},
    "li2017": {"train_h": 2.85, "infer_s": 27.6, "accuracy": 0.9852},
    "boulch2017": {"train_h": 1.52, "infer_s": 22.1, "accuracy": 0.9867},
}
DEFAULT_CACHE = Path.home() / ".cache" / "spectralgrasp"
STANDARD = {"scenes": 10, "seed": 0}
QUICK_STANDARD = {"scenes": 5, "seed": 0}


def standard_dataset(cache: Path | None, quick: bool, console=None) -> Path:
    """The standard simulated dataset, made once into the cache folder and reused."""
    from spectralgrasp.datasets.make import make_dataset

    std = QUICK_STANDARD if quick else STANDARD
    root = Path(cache) if cache else DEFAULT_CACHE
    folder = root / (f"standard-{std['scenes']}-seed{std['seed']}" + ("-quick" if quick else ""))
    if not (folder / "manifest.json").exists():
        if console:
            console.print(f"making the standard dataset in {folder} (once; reused afterwards)")
        make_dataset(folder, n_scenes=std["scenes"], seed=std["seed"], quick=quick)
    return folder


def timing_image(source) -> tuple[np.ndarray, np.ndarray, str]:
    split = "test" if source.images.get("test") else "train"
    im = source.images[split][0]
    spectra = im.read_rows(0, im.shape[0])
    return spectra, np.isfinite(spectra).all(axis=2), im.name


def _pct(ci) -> str:
    return f"[{ci[0] * 100:.1f}, {ci[1] * 100:.1f}]" if ci and None not in ci else ""


def _figure(path: Path, models: dict[str, dict[str, Any]], caption: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_sample = any(m.get("oa_ci95_by_sample") for m in models.values())
    new = all(m.get("new_samples") for m in models.values()) and bool(models)
    cols = (
        ["model", "OA % [95 % CI, pixels]"]
        + (["CI, samples"] if by_sample else [])
        + ["AA %", "kappa", "train s", "infer s / image", "Mpx/s", "params"]
        + ([f"OA % new samples ({next(iter(models.values()))['new_samples'].get('n_samples')})"] if new else [])
    )
    rows = []
    for n, m in models.items():
        row = [n, f"{m['oa'] * 100:.2f} [{m['oa_ci95'][0] * 100:.2f}, {m['oa_ci95'][1] * 100:.2f}]"]
        row += [_pct(m.get("oa_ci95_by_sample"))] if by_sample else []
        row += [
            f"{m['aa'] * 100:.2f}",
            f"{m['kappa']:.4f}",
            f"{m['train_s']:.0f}",
            f"{m['infer_s_per_image']:.2f}",
            f"{m['pixels_per_s'] / 1e6:.3f}",
            f"{m['params']}",
        ]
        if new:
            ns = m["new_samples"]
            row += [f"{ns['oa'] * 100:.2f} {_pct(ns.get('oa_ci95_by_sample'))}"]
        rows.append(row)
    fig, axes = plt.subplots(
        1, 2, figsize=(15 if new else 13, 3.2), gridspec_kw={"width_ratios": [2.2 if new else 1.6, 1]}
    )
    t = axes[0].table(cellText=rows, colLabels=cols, loc="center")
    t.auto_set_font_size(False)
    t.set_fontsize(8)
    t.auto_set_column_width(list(range(len(cols))))
    t.scale(1, 1.4)
    axes[0].set_title(
        "measured here (CPU)"
        + (
            "; CIs over samples: bootstrap over physical samples"
            if by_sample
            else "; params of svm: support-vector values + coefficients, of rf: tree nodes"
        ),
        fontsize=8,
    )
    fig.suptitle(caption, fontsize=7)
    prow = [[n, f"{p['train_h']:.2f}", f"{p['infer_s']:.1f}", f"{p['accuracy'] * 100:.2f}"] for n, p in PAPER.items()]
    t2 = axes[1].table(cellText=prow, colLabels=["model", "train h", "infer s / image", "accuracy %"], loc="center")
    t2.auto_set_font_size(False)
    t2.set_fontsize(8)
    t2.scale(1, 1.4)
    axes[1].set_title("paper (GPU, its own data)", fontsize=8)
    for a in axes:
        a.axis("off")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def read_run(path: Path) -> dict[str, Any]:
    """A saved result of `run` (its --json file), or a FieldError naming what is wrong with the file."""
    from spectralgrasp.errors import FieldError

    fix = "pass files written by `spectralgrasp experiment classifiers --json`"
    try:
        r = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise FieldError(str(path), "(file)", f"not a readable JSON file ({e})", fix) from None
    if not isinstance(r, dict) or r.get("experiment") != "classifiers" or not isinstance(r.get("models"), dict):
        raise FieldError(str(path), "experiment", "not a classifier comparison", fix)
    return r


def samples_of(folder: Path) -> set[tuple[str, str, str]]:
    """A dataset's physical samples as (fibre, dye, material draw): equal only for the same sample."""
    samples = json.loads((Path(folder) / "samples.json").read_text())
    return {(s["fibre"], s["dye"], repr(sorted(s["variation"].items()))) for s in samples}


def shared_samples(a: Path, b: Path) -> int:
    """How many physical samples of dataset `b` are also in dataset `a`."""
    return len(samples_of(a) & samples_of(b))


def new_sample_images(source, data: Path | None, new: Path, also: tuple[Path, ...] = ()) -> list:
    """Every labelled image of dataset `new` (all splits), after checking that it can score models
    trained on `source` (a dataset at `data`): same classes and bands, no physical sample shared
    with the training data or with the datasets `also` (scored beside it, so pooled)."""
    from spectralgrasp.errors import FieldError
    from spectralgrasp.perception.classify import WAVELENGTH_TOL_NM, grid_difference_nm
    from spectralgrasp.perception.pixels import open_source

    if data is None:
        raise FieldError(
            "experiment classifiers",
            "new_samples",
            "scoring new samples needs a dataset to train on",
            "train on a dataset folder (--data, or the standard one), not on --cube",
        )
    other = open_source(new)
    if tuple(other.labels) != tuple(source.labels):
        raise FieldError(
            str(new),
            "labels",
            f"classes {list(other.labels)} differ from the training data's {list(source.labels)}",
            "make the new dataset with the same fibres",
        )
    if (
        other.n_bands != source.n_bands
        or grid_difference_nm(other.wavelength_nm, source.wavelength_nm) > WAVELENGTH_TOL_NM
    ):
        raise FieldError(
            str(new),
            "wavelength_nm",
            "the new dataset's bands differ from the training data's",
            "make it with the same sensor (--quick or not, as the training data)",
        )
    for ref, what in [(data, "the training data")] + [(a, "another new-sample dataset") for a in also]:
        n = shared_samples(ref, new)
        if n:
            raise FieldError(
                str(new),
                "samples",
                f"{n} physical samples are also in {what} {ref}",
                "make each new dataset with its own --seed",
            )
    return [im for ims in other.images.values() for im in ims]


def score_new_samples(
    sets: list[tuple[Path, list]], mnf, run, n_classes: int, input_kind: str, patch_px: int
) -> dict[str, Any]:
    """Figures over every labelled pixel of the new-sample datasets, pooled (samples keyed
    "<dataset index>/<sample>": the same sample id in two datasets is two samples), and each one's."""
    from spectralgrasp.perception.train import _accuracy_stats, evaluate, sample_bootstrap_ci

    conf, counts, per = np.zeros((n_classes, n_classes), np.int64), {}, {}
    for i, (path, images) in enumerate(sets):
        e = evaluate(images, mnf, run, n_classes, input_kind, patch_px)
        per[str(path)] = {
            k: e.get(k) for k in ("oa", "aa", "kappa", "oa_ci95_by_sample", "n_samples", "n", "sample_counts")
        }
        conf += np.asarray(e["confusion"], np.int64)
        counts.update({f"{i}/{k}": v for k, v in (e.get("sample_counts") or {}).items()})
    st = _accuracy_stats(conf)
    return {
        "oa": st["oa"],
        "aa": st["aa"],
        "kappa": st["kappa"],
        "oa_ci95": st["oa_ci95"],
        "oa_ci95_by_sample": sample_bootstrap_ci(counts),
        "n_samples": len(counts),
        "n": st["n"],
        "sample_counts": counts,
        "confusion": conf.tolist(),
        "per_dataset": per,
    }


def _versus_best_other(scores: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """{oa per model, best model, ours minus the best other model paired over samples} for one set of
    scores ({model: {"oa", "sample_counts"}}): the gap to the leader, or ours' lead over the runner-up."""
    from spectralgrasp.perception.train import paired_sample_bootstrap_ci

    oa = {k: m["oa"] for k, m in scores.items()}
    out: dict[str, Any] = {"oa": oa, "best_model": max(oa, key=oa.get)}
    others = [k for k in scores if k != "ours"]
    if "ours" in scores and others and scores["ours"].get("sample_counts"):
        rival = max(others, key=oa.get)
        out["ours_minus_best_other"] = {
            "model": rival,
            "oa_ci95_by_sample": paired_sample_bootstrap_ci(
                scores[rival]["sample_counts"], scores["ours"]["sample_counts"]
            ),
        }
    return out


def _classical(
    name: str,
    source,
    seed: int,
    quick: bool,
    spectra: np.ndarray,
    mask: np.ndarray,
    say,
    by_sample: bool,
    extra: list | None = None,
) -> dict[str, Any]:
    """Tune, fit and score a classical reference (perception/classical.py) on the standardised
    bands, in the figures' format of the networks. Its time per image is measured on up to
    CLASSICAL_TIMING_PX of the timing image's valid pixels and scaled to all of them (an SVM's
    cost is linear in the pixels; `infer_timed_pixels` says how many were timed)."""
    from spectralgrasp.perception.classical import SOURCES, ClassicalConfig, fit_classical
    from spectralgrasp.perception.train import TrainConfig, evaluate, fit_source_mnf, gather_pool
    from spectralgrasp.provenance import timed

    cfg = ClassicalConfig.quick(model=name, seed=seed) if quick else ClassicalConfig(model=name, seed=seed)
    t0 = time.perf_counter()
    bands = fit_source_mnf(source, TrainConfig(features="bands"))
    n_cls = len(source.labels)
    cap = cfg.max_train_per_class
    train, _ = gather_pool(source.images["train"], n_cls, bands, cap, 0, seed, "spectrum")
    val, _ = gather_pool(source.images.get("validation", []), n_cls, bands, cap, 0, seed + 1, "spectrum")
    say(f"{name}: grid search on {len(train)} + {len(val)} pixels ({bands.n_components} standardised bands)")
    fitted = fit_classical(train.x, train.y, val.x, val.y, cfg, by_sample)
    train_s = time.perf_counter() - t0
    t = (
        evaluate(source.images["test"], bands, fitted.run(n_cls), n_cls, "spectrum")
        if source.images.get("test")
        else {}
    )
    rows, cols = np.nonzero(mask)
    take = min(rows.size, CLASSICAL_TIMING_PX)
    sub = spectra[rows[:take], cols[:take]]
    run_fn = fitted.run(n_cls)
    run_fn(sub[:64])
    timed_s = timed(lambda: run_fn(bands.apply(sub)), runs=1, warmup=0)["median_s"]
    infer = timed_s * rows.size / max(take, 1)
    est = fitted.estimator
    params = (
        int(est.support_vectors_.size + est.dual_coef_.size)
        if name == "svm"
        else int(sum(tr.tree_.node_count for tr in est.estimators_))
    )
    scored: dict[str, Any] = {}
    if extra is not None:
        say(f"{name}: scoring the new samples")
        scored["new_samples"] = score_new_samples(extra, bands, run_fn, n_cls, "spectrum", 1)
    return {
        **scored,
        "oa": t.get("oa"),
        "aa": t.get("aa"),
        "kappa": t.get("kappa"),
        "oa_ci95": t.get("oa_ci95"),
        "train_s": train_s,
        "infer_s_per_image": infer,
        "pixels_per_s": float(rows.size) / infer,
        "default_runtime": "sklearn",
        "infer_s_per_image_default_runtime": infer,
        "infer_timed_pixels": take,
        "params": params,
        "params_meaning": "support vectors x bands + dual coefficients" if name == "svm" else "tree nodes",
        "best_params": fitted.best_params,
        "cv_aa": fitted.cv_aa,
        "cv": "validation split as the held-out fold"
        if by_sample
        else f"{cfg.folds}-fold stratified over the training and validation pixels",
        "grid": fitted.grid,
        "train_pixels": fitted.n_train,
        "features": f"{bands.n_components} standardised bands",
        "test_pixels": t.get("n"),
        "oa_ci95_by_sample": t.get("oa_ci95_by_sample"),
        "test_samples": t.get("n_samples"),
        "sample_counts": t.get("sample_counts"),
        "per_class_accuracy": t.get("per_class_accuracy"),
        "confusion": t.get("confusion"),
        "source": SOURCES[name],
    }


CLASSICAL_TIMING_PX = 50_000


def run(
    json_path: Path,
    *,
    data: Path | None = None,
    cube: Path | None = None,
    gt: Path | None = None,
    scene: str | None = None,
    scene_dir: Path | None = None,
    split: str = "random:0.1",
    models: list[str] | None = None,
    seed: int = 0,
    cache: Path | None = None,
    quick: bool = False,
    threads: int = 2,
    train_threads: int = 1,
    new_samples: list[Path] | None = None,
    features: str = "mnf",
    train_overrides: dict[str, Any] | None = None,
    console=None,
) -> ExperimentResult:
    import torch

    from spectralgrasp.perception.classical import CLASSICAL_NAMES
    from spectralgrasp.perception.classify import Classifier
    from spectralgrasp.perception.modeldir import ModelDir
    from spectralgrasp.perception.models import MODEL_NAMES, get_spec
    from spectralgrasp.perception.pixels import labelled_image_source, open_source
    from spectralgrasp.perception.train import TrainConfig, fit_source_mnf, save_result, torch_run, train_model
    from spectralgrasp.provenance import machine_info

    json_path = Path(json_path)
    names = [m.strip() for m in (models or MODEL_NAMES + CLASSICAL_NAMES) if m.strip()]
    for n in names:
        if n not in CLASSICAL_NAMES:
            get_spec(n)
    say = console.print if console else (lambda *a, **k: None)
    t_start = time.perf_counter()
    if scene is not None:
        from spectralgrasp.datasets.public import load_public

        source = labelled_image_source(load_public(scene, scene_dir), split, seed)
    elif cube is not None:
        from spectralgrasp.datasets.loaders import load_labeled

        source = labelled_image_source(load_labeled(cube, gt), split, seed)
    else:
        data = data if data is not None else standard_dataset(cache, quick, console)
        source = open_source(data)
    new_samples = [Path(p) for p in (new_samples or [])]
    extra = [
        (p, new_sample_images(source, None if cube is not None else data, p, tuple(new_samples[:i])))
        for i, p in enumerate(new_samples)
    ] or None
    over = dict(train_overrides or {}, features=features)
    cfg_of = (
        (lambda n: TrainConfig.quick(model=n, seed=seed, **over))
        if quick
        else (lambda n: TrainConfig(model=n, seed=seed, **over))
    )
    torch.set_num_threads(train_threads)
    say(f"fitting MNF on the training pixels ({source.n_bands} bands)")
    t0 = time.perf_counter()
    mnf = fit_source_mnf(source, cfg_of("ours"))
    mnf_s = time.perf_counter() - t0
    spectra, mask, image_name = timing_image(source)
    models_dir = json_path.parent / (json_path.stem + "_models")
    out: dict[str, dict[str, Any]] = {}
    by_sample = cube is None and scene is None
    for n in names:
        if n in CLASSICAL_NAMES:
            out[n] = _classical(n, source, seed, quick, spectra, mask, say, by_sample, extra)
            say(
                f"{n}: OA {out[n]['oa']:.4f}, AA {out[n]['aa']:.4f}, {out[n]['best_params']}, "
                f"train {out[n]['train_s']:.0f} s"
            )
            write_json(json_path.with_suffix(".partial.json"), {"models": out, "complete": False})
            continue
        say(f"{n}: training")
        torch.set_num_threads(train_threads)
        t0 = time.perf_counter()
        res = train_model(source, cfg_of(n), mnf=mnf)
        train_s = time.perf_counter() - t0
        path = save_result(models_dir / n, res, source, f"spectralgrasp experiment classifiers (model {n})")
        torch.set_num_threads(threads)
        md = ModelDir.load(path)
        infer = _infer_s(Classifier(md, "onnx", threads=threads), spectra, mask, quick)
        shipped = Classifier(md, "auto", threads=threads)  # what `classify` runs by default
        shipped_s = infer if shipped.runtime == "onnx" else _infer_s(shipped, spectra, mask, quick)
        t = res.test or {}
        out[n] = {
            "oa": t.get("oa"),
            "aa": t.get("aa"),
            "kappa": t.get("kappa"),
            "oa_ci95": t.get("oa_ci95"),
            "train_s": train_s,
            "infer_s_per_image": infer,
            "pixels_per_s": float(mask.sum()) / infer,
            "default_runtime": shipped.runtime,
            "infer_s_per_image_default_runtime": shipped_s,
            "params": int(sum(p.numel() for p in res.model.parameters())),
            "best_epoch": res.fit.best_epoch,
            "epochs_run": sum(1 for h in res.fit.history if h["phase"] == "train"),
            "test_pixels": t.get("n"),
            "oa_ci95_by_sample": t.get("oa_ci95_by_sample"),
            "test_samples": t.get("n_samples"),
            "sample_counts": t.get("sample_counts"),
            "per_class_accuracy": t.get("per_class_accuracy"),
            "confusion": t.get("confusion"),
            "source": get_spec(n).source,
            "features": f"{res.mnf.n_components} {'standardised bands' if features == 'bands' else 'MNF components'}",
            "train_pixels": res.pools["train"],
            "train_steps": res.fit.steps,
            "best_step": res.fit.best_step,
        }
        say(f"{n}: OA {out[n]['oa']:.4f}, AA {out[n]['aa']:.4f}, train {train_s:.0f} s, {infer:.2f} s / image")
        if extra is not None:
            say(f"{n}: scoring the new samples")
            spec = get_spec(n)
            e = score_new_samples(extra, res.mnf, torch_run(res.model), len(source.labels), spec.input, spec.patch_px)
            out[n]["new_samples"] = e
            say(f"{n}: OA {e['oa']:.4f} on {e['n_samples']} new samples")
        write_json(json_path.with_suffix(".partial.json"), {"models": out, "complete": False})
    best = max(out.values(), key=lambda m: m["oa"])["oa"] if out else None
    summary = {
        n: {
            "oa": m["oa"],
            "oa_ci95": m["oa_ci95"],
            "train_s": round(m["train_s"], 1),
            "infer_s_per_image": round(m["infer_s_per_image"], 3),
        }
        for n, m in out.items()
    }
    if out:
        vs = _versus_best_other(out)
        summary["best_model"] = vs["best_model"]
        if "ours_minus_best_other" in vs:
            summary["ours_minus_best_other"] = vs["ours_minus_best_other"]
    if out and extra is not None:
        summary["new_samples"] = {
            "paths": [str(p) for p in new_samples],
            **_versus_best_other({k: m["new_samples"] for k, m in out.items()}),
            "per_dataset": {
                str(p): _versus_best_other({k: m["new_samples"]["per_dataset"][str(p)] for k, m in out.items()})
                for p in new_samples
            },
        }
    networks = {k: m for k, m in out.items() if k not in CLASSICAL_NAMES}
    if networks:
        best_net = max(networks, key=lambda k: networks[k]["oa"])
        summary["best_network"] = best_net
        if "ours" in networks:
            summary["ours_vs_best_network_oa_pp"] = (networks["ours"]["oa"] - networks[best_net]["oa"]) * 100
        for ref in CLASSICAL_NAMES:
            if ref in out:
                summary[f"networks_below_{ref}"] = sorted(k for k, m in networks.items() if m["oa"] < out[ref]["oa"])
    if "ours" in out and "li2017" in out:
        summary["ours_vs_best_oa_pp"] = (out["ours"]["oa"] - best) * 100
        summary["li2017_over_ours_inference_time"] = (
            out["li2017"]["infer_s_per_image"] / out["ours"]["infer_s_per_image"]
        )
        summary["li2017_over_ours_inference_time_default_runtimes"] = (
            out["li2017"]["infer_s_per_image_default_runtime"] / out["ours"]["infer_s_per_image_default_runtime"]
        )
    result = {
        "experiment": "classifiers",
        "quick": bool(quick),
        "data": source.description.get("data"),
        "split": source.description.get("split"),
        "labels": list(source.labels),
        "seed": seed,
        "image": {
            "name": image_name,
            "shape": list(spectra.shape),
            "valid_pixels": int(mask.sum()),
            "bands": int(spectra.shape[2]),
        },
        "mnf": {"n_components": mnf.n_components, "rule": mnf.rule, "regularisation": mnf.regularisation},
        "mnf_fit_s": mnf_s,
        "machine": dict(machine_info(), torch_threads_train=train_threads, inference_threads=threads),
        "models": out,
        "summary": summary,
        "paper": PAPER,
        "notes": "All models on the same MNF features and pools; times on a shared CPU, not the paper's GPU. "
        "The paper's figures are context, not targets; nothing was tuned to them or to the test split.",
        "runtime_s": time.perf_counter() - t_start,
    }
    write_json(json_path, result)
    json_path.with_suffix(".partial.json").unlink(missing_ok=True)
    plot(result, json_path.with_suffix(".png"))
    return ExperimentResult("classifiers", result, json_path)


def _infer_s(clf, spectra: np.ndarray, mask: np.ndarray, quick: bool) -> float:
    """Seconds to classify every pixel of `mask`: median of 2 runs (1 when quick), after a warm-up on
    64 rows (session start, first allocations, numba's compilation)."""
    from spectralgrasp.provenance import timed

    clf.predict_array(spectra[:64], mask[:64])
    return timed(lambda: clf.predict_array(spectra, mask), runs=1 if quick else 2, warmup=0)["median_s"]


def plot(result: dict[str, Any], path: Path) -> None:
    """The comparison table as a figure beside the paper's, from a result of `run` (or its JSON)."""
    d = result.get("data") or {}
    split = result.get("split") or {}
    shape = result.get("image", {}).get("shape") or ["?"] * 3
    caption = (
        f"{d.get('kind')} {d.get('path', '')}, split {split.get('kind', '')}, seed {result.get('seed')}, "
        f"image {shape[0]}x{shape[1]}x{shape[2]}"
        + (
            f"; new samples: {', '.join(new.get('paths') or [new.get('path', '')])}"
            if (new := result.get("summary", {}).get("new_samples"))
            else ""
        )
    )
    _figure(Path(path), result["models"], caption)


__all__ = ["run", "plot", "read_run", "standard_dataset", "PAPER"]
