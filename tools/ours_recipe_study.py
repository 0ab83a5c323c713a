"""Is our model's seed-to-seed spread the constant learning rate's doing? Averaged weights against the
last step's, over several seeds.

    uv run --frozen python tools/ours_recipe_study.py [--data DATASET] [--seeds 0,1,2,3,4] [--json out.json]

Why: in `experiment classifiers` ours' validation AA swings by several points from one epoch to
the next (0.87-0.94 at seed 1) while its training loss barely moves, and its test OA moves by ~5 pp
between seeds (`experiment classifiers-seeds`). With Adam at a constant learning rate the weights
keep jumping around a minimum; an exponential moving average of the weights (Polyak averaging; the
"EMA" of Tarvainen & Valpola 2017, Izmailov et al. 2018 for SWA) sits nearer its centre at no
inference cost. Recipes here: the default (`TrainConfig()`), and `ema_decay` 0.99 and 0.998
(memories of ~100 and ~500 steps; an epoch is 200).

Per seed, as `experiment classifiers --seed S` does for ours: the MNF fitted on the training pixels
with that seed, then each recipe trained. Reported: best validation AA and its epoch, and the test OA
with the test split's per-sample counts. The rule, fixed before running: a recipe would replace the
default only if its mean best validation AA over the seeds is higher; the test figures are reported,
never used to choose. Figures: docs/perception-classifiers.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

RECIPES = (("default", {}), ("ema 0.99", {"ema_decay": 0.99}), ("ema 0.998", {"ema_decay": 0.998}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache/spectralgrasp/standard-10-seed0")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()

    import torch

    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import TrainConfig, fit_source_mnf, train_model

    torch.set_num_threads(1)
    src = open_source(a.data)
    rows = []
    for seed in (int(s) for s in a.seeds.split(",")):
        mnf = fit_source_mnf(src, TrainConfig(model="ours", seed=seed))
        for name, kw in RECIPES:
            t0 = time.perf_counter()
            res = train_model(src, TrainConfig(model="ours", seed=seed, **kw), mnf=mnf)
            rows.append({"recipe": name, "seed": seed, "best_val_aa": res.fit.best_val_aa,
                         "best_epoch": res.fit.best_epoch, "test_oa": res.test["oa"],
                         "train_s": round(time.perf_counter() - t0, 1), "sample_counts": res.test["sample_counts"]})
            print({k: v for k, v in rows[-1].items() if k != "sample_counts"}, flush=True)
    summary = {}
    for name, _ in RECIPES:
        val = [r["best_val_aa"] for r in rows if r["recipe"] == name]
        test = [r["test_oa"] for r in rows if r["recipe"] == name]
        summary[name] = {"val_aa_mean": statistics.fmean(val), "val_aa_sd": statistics.stdev(val) if len(val) > 1 else 0,
                         "test_oa_mean": statistics.fmean(test),
                         "test_oa_sd": statistics.stdev(test) if len(test) > 1 else 0}
        print(name, {k: round(v, 4) for k, v in summary[name].items()}, flush=True)
    chosen = max(summary, key=lambda n: summary[n]["val_aa_mean"])
    print(f"chosen on validation: {chosen}")
    if a.json:
        from spectralgrasp.util_io import write_json

        write_json(a.json, {"data": str(a.data), "seeds": a.seeds, "runs": rows, "summary": summary,
                            "chosen_on_validation": chosen})


if __name__ == "__main__":
    main()
