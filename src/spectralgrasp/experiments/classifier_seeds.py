"""Experiment 4 over several training seeds: is a gap between two classifiers larger than what
another seed would give?

One `experiment classifiers` run trains every model once. Its OA then carries two kinds of chance
that its intervals do not separate: which physical samples the test split holds (`oa_ci95_by_sample`
answers that) and how the model happened to train -- the seed draws the training pixels, the initial
weights and the batches, and early stopping keeps whichever epoch scored best on a small validation
split. A gap between two models in one run can be either. The usual remedy is the mean and standard
deviation over several trainings, which is what this adds.

This module combines runs of the same comparison that differ only in `--seed`:

    for s in 0 1 2 3 4; do spectralgrasp experiment classifiers --seed $s --json runs/seed$s.json; done
    spectralgrasp experiment classifiers-seeds runs/seed*.json --json runs/seeds.json

(the runs are independent, so they can run one after the other or on several machines). It checks
that they are the same comparison (data, split, labels, models) with distinct seeds, and reports per
model the OA over seeds (mean, sample standard deviation, range) and, where the test split is by
physical sample (a dataset: the same test pixels in every run), the seed-pooled OA with its bootstrap
interval over samples. The summary ranks the models by mean OA and gives ours minus the best other
model per seed, its mean, and paired over the test samples on the seed-pooled counts.

For a labelled `.mat` / ENVI cube the seed also redraws the random split, so the runs are repeated
random splits (what the benchmark literature reports) and there is no interval over samples.
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

from spectralgrasp.errors import FieldError
from spectralgrasp.experiments.classifiers import _versus_best_other
from spectralgrasp.util_io import atomic_path

_SAME = ("data", "split", "labels", "quick")  # what every combined run must share
_PER_MODEL = ("oa", "aa", "kappa", "train_s", "infer_s_per_image")  # what every model entry must hold


def _check_same(runs: list[tuple[str, dict[str, Any]]]) -> None:
    if len(runs) < 2:
        raise FieldError(
            runs[0][0] if runs else "(runs)",
            "runs",
            f"{len(runs)} run given, at least 2 needed",
            "pass the JSON files of runs with different --seed",
        )

    def same(r: dict[str, Any], k: str):  # a labelled cube's split names its seed: the seed may differ
        v = r.get(k)
        return {kk: vv for kk, vv in v.items() if kk != "seed"} if k == "split" and isinstance(v, dict) else v

    (p0, r0), seen = runs[0], {}
    for p, r in runs:
        for k in _SAME:
            if same(r, k) != same(r0, k):
                raise FieldError(
                    p, k, f"differs from {p0}'s: not the same comparison", "combine runs that differ only in --seed"
                )
        if set(r["models"]) != set(r0["models"]):
            raise FieldError(
                p,
                "models",
                f"{sorted(r['models'])} differ from {p0}'s {sorted(r0['models'])}",
                "run every seed with the same --models",
            )
        for n, m in r["models"].items():
            bad = [k for k in _PER_MODEL if not isinstance((m or {}).get(k), (int, float))]
            if bad:
                raise FieldError(
                    p,
                    f"models.{n}.{bad[0]}",
                    "missing or not a number",
                    "pass the complete file written by `spectralgrasp experiment classifiers --json`",
                )
        if r.get("seed") in seen:
            raise FieldError(
                p,
                "seed",
                f"seed {r.get('seed')} is also the seed of {seen[r.get('seed')]}",
                "combine runs of distinct seeds (a run given twice would count twice)",
            )
        seen[r.get("seed")] = p


def _pooled_counts(runs: list[dict[str, Any]], name: str) -> dict[str, list[int]] | None:
    """Correct / labelled pixels per test sample, summed over the runs (None without sample counts or
    when the runs' test samples differ, as for repeated random splits)."""
    per_run = [r["models"][name].get("sample_counts") for r in runs]
    if not all(per_run) or any(
        sorted(c) != sorted(per_run[0]) or any(c[k][1] != per_run[0][k][1] for k in c) for c in per_run
    ):
        return None
    return {k: [sum(c[k][0] for c in per_run), sum(c[k][1] for c in per_run)] for k in sorted(per_run[0])}


def combine(runs: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """The figures over seeds of runs (path, result) of the same comparison; see the module docstring."""
    from spectralgrasp.perception.train import sample_bootstrap_ci

    _check_same(runs)
    ordered = sorted(runs, key=lambda pr: pr[1].get("seed"))
    results = [r for _, r in ordered]
    seeds = [r.get("seed") for r in results]
    names = list(results[0]["models"])
    models: dict[str, dict[str, Any]] = {}
    for n in names:
        oa = [r["models"][n]["oa"] for r in results]
        counts = _pooled_counts(results, n)
        m = {
            "oa_by_seed": dict(zip(map(str, seeds), oa)),
            "oa_mean": statistics.fmean(oa),
            "oa_sd": statistics.stdev(oa),
            "oa_min": min(oa),
            "oa_max": max(oa),
            "aa_mean": statistics.fmean(r["models"][n]["aa"] for r in results),
            "kappa_mean": statistics.fmean(r["models"][n]["kappa"] for r in results),
            "best_epoch_by_seed": dict(zip(map(str, seeds), (r["models"][n].get("best_epoch") for r in results))),
            "train_s_median": statistics.median(r["models"][n]["train_s"] for r in results),
            "infer_s_per_image_median": statistics.median(r["models"][n]["infer_s_per_image"] for r in results),
            "params": results[0]["models"][n].get("params"),
        }
        if counts:
            ok, tot = sum(c[0] for c in counts.values()), sum(c[1] for c in counts.values())
            m.update(
                oa_pooled=ok / tot,
                oa_ci95_by_sample=sample_bootstrap_ci(counts),
                test_samples=len(counts),
                sample_counts=counts,
            )
        models[n] = m
    mean = {n: m["oa_mean"] for n, m in models.items()}
    # the experiment's own ranking and paired interval, on the means and the seed-pooled counts
    vs = _versus_best_other(
        {n: {"oa": m["oa_mean"], "sample_counts": m.get("sample_counts")} for n, m in models.items()}
    )
    summary: dict[str, Any] = {
        "seeds": seeds,
        "oa_mean": mean,
        "oa_sd": {n: m["oa_sd"] for n, m in models.items()},
        "best_model": vs["best_model"],
        "best_model_by_seed": {
            str(s): max(r["models"], key=lambda k: r["models"][k]["oa"]) for s, r in zip(seeds, results)
        },
    }
    others = [n for n in names if n != "ours"]
    if "ours" in models and others:
        rival = max(others, key=mean.get)
        diff = [(r["models"]["ours"]["oa"] - max(r["models"][k]["oa"] for k in others)) * 100 for r in results]
        summary["ours_vs_best_mean_pp"] = (mean["ours"] - max(mean.values())) * 100
        summary["ours_minus_best_other"] = {
            "model": rival,
            "mean_pp": (mean["ours"] - mean[rival]) * 100,
            "by_seed_pp": dict(zip(map(str, seeds), diff)),  # against that seed's best other model
            "oa_ci95_by_sample": vs.get("ours_minus_best_other", {}).get("oa_ci95_by_sample"),
        }
        if "li2017" in models:
            summary["li2017_over_ours_inference_time"] = (
                models["li2017"]["infer_s_per_image_median"] / models["ours"]["infer_s_per_image_median"]
            )
            for key, field in (("", "infer_s_per_image"), ("_default_runtimes", "infer_s_per_image_default_runtime")):
                if all(
                    field in r["models"][n] for r in results for n in ("ours", "li2017")
                ):  # runs that timed the default runtimes too
                    summary[f"li2017_over_ours_inference_time{key}_by_seed"] = {
                        str(s): r["models"]["li2017"][field] / r["models"]["ours"][field]
                        for s, r in zip(seeds, results)
                    }
    r0 = results[0]
    return {
        "experiment": "classifiers-seeds",
        "runs": [p for p, _ in ordered],
        "data": r0.get("data"),
        "split": r0.get("split"),
        "labels": r0.get("labels"),
        "quick": r0.get("quick"),
        "image": r0.get("image"),
        "mnf": {str(s): r.get("mnf") for s, r in zip(seeds, results)},
        "machine": r0.get("machine"),
        "models": models,
        "summary": summary,
        "notes": "Each run trains every model once with its --seed (training pixels, weights, batches); the "
        "test pixels are the same in every run of a dataset. oa_sd is the sample standard deviation "
        "over seeds; oa_ci95_by_sample bootstraps the seed-pooled counts over the test samples.",
    }


def plot(result: dict[str, Any], path: Path) -> None:
    """Each model's OA per seed (dots) and its mean +- sd (bar), best mean first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = result["models"]
    order = sorted(models, key=lambda n: -models[n]["oa_mean"])
    fig, ax = plt.subplots(figsize=(7, 3.4))
    for i, n in enumerate(order):
        m = models[n]
        ax.errorbar([i], [m["oa_mean"] * 100], yerr=[m["oa_sd"] * 100], fmt="s", color="k", capsize=4)
        ax.plot(
            [i + 0.15] * len(m["oa_by_seed"]),
            [v * 100 for v in m["oa_by_seed"].values()],
            "o",
            ms=4,
            color="tab:orange" if n == "ours" else "tab:blue",
            alpha=0.7,
        )
    ax.set_xticks(range(len(order)), order)
    ax.set_ylabel("OA %")
    s, split = result["summary"], (result.get("split") or {}).get("kind", "")
    ax.set_title(
        f"OA on the test pixels ({split}) over seeds {s['seeds']}:\nmean +- sd (squares), each seed (dots)", fontsize=8
    )
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


__all__ = ["combine", "plot"]
