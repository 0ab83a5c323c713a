"""Training recipes, widths and the input standardisation of our model, compared over several seeds
on validation (prompted by ours' seed-to-seed spread in `experiment classifiers-seeds`).

    uv run --frozen python studies/ours_recipe_study.py [--data DATASET] [--seeds 0,1,2,3,4] [--json out.json]

Why: in `experiment classifiers` ours' validation AA swings by several points from one epoch to
the next (0.87-0.94 at seed 1) while its training loss barely moves, and its test OA moves by ~5 pp
between seeds (`experiment classifiers-seeds`). With Adam at a constant learning rate the weights
keep jumping around a minimum; an exponential moving average of the weights (Polyak averaging; the
"EMA" of Tarvainen & Valpola 2017, Izmailov et al. 2018 for SWA) sits nearer its centre at no
inference cost. Recipes here: the default (`TrainConfig()`), and `ema_decay` 0.99 and 0.998
(memories of ~100 and ~500 steps; an epoch is 200). Also, as a question of capacity rather than of the
optimiser (Hu et al.'s 26 k-parameter network varies least over seeds): ours with 12 / 24, 16 / 32 and
32 / 64 channels instead of 8 / 16 (study-only model names, never saved; each costs more per pixel:
`--time-widths` times the networks in ONNX Runtime and in ours' numba kernel). And "no input
standardisation": ours as it was before, without `OursNet.standardise` (the MNF components'
signal variances run from ~1 to a few hundred). And, as a fairness check of that change, Hu et al.
with and without the same standardisation in front ("hu2015", "hu2015 input standardisation").

The default now has the input standardisation (chosen by this study's rule), so the "default" and
"ema" recipes include it; the widths are built without it, as they were measured. The EMA figures in
docs/perception-classifiers.md were measured on the default before it (without).

Per seed, as `experiment classifiers --seed S` does for ours: the MNF fitted on the training pixels
with that seed, then each recipe trained. Reported: best validation AA and its epoch, and the test OA
with the test split's per-sample counts. The rule, fixed before running: a recipe would replace the
default only if its mean best validation AA over the seeds is higher; the test figures are reported,
never used to choose. Figures: docs/perception-classifiers.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

WIDTHS = ((8, 16), (12, 24), (16, 32), (32, 64))  # channels of ours' two blocks; the first is the default
RECIPES = (
    ("default", {}),
    ("ema 0.99", {"ema_decay": 0.99}),
    ("ema 0.998", {"ema_decay": 0.998}),
    *((f"channels {a}/{b}", {"model": f"ours_{a}_{b}"}) for a, b in WIDTHS[1:]),
    ("no input standardisation", {"model": "ours_unstandardised"}),
    # the fairness question the change raises: would a baseline gain from the same standardisation?
    ("hu2015", {"model": "hu2015"}),
    ("hu2015 input standardisation", {"model": "hu2015_standardised"}),
)


def _register_study_models() -> None:
    """The study-only model names of RECIPES (never saved) beside the registry's."""
    import torch

    import spectralgrasp.perception.models as models
    from spectralgrasp.perception.models.hu2015 import SPEC as HU
    from spectralgrasp.perception.models.ours import SPEC, OursNet

    registered = models._specs
    extra = {
        f"ours_{a}_{b}": dataclasses.replace(
            SPEC, name=f"ours_{a}_{b}", build=lambda nf, nc, ch=(a, b): OursNet(nf, nc, channels=ch, standardise=False)
        )
        for a, b in WIDTHS[1:]
    }
    extra["ours_unstandardised"] = dataclasses.replace(
        SPEC, name="ours_unstandardised", build=lambda nf, nc: OursNet(nf, nc, standardise=False)
    )

    def hu_standardised(nf: int, nc: int) -> torch.nn.Module:  # Hu et al.'s net after ours' input standardisation
        return torch.nn.Sequential(torch.nn.BatchNorm1d(nf, affine=False), HU.build(nf, nc))

    extra["hu2015_standardised"] = dataclasses.replace(HU, name="hu2015_standardised", build=hu_standardised)
    models._specs = lambda: {**registered(), **extra}


def time_widths(n_features: int = 14, n_pixels: int = 445_952, runs: int = 5) -> dict[str, dict[str, float]]:
    """Seconds per cube of each width's network (without the MNF, which is the same for all), median
    of `runs`, on random features: the exported inference form in ONNX Runtime on 2 threads, and ours'
    compiled numba kernel (`models/ours_kernel.py`) on 2 threads (two halves of the pixels, as the
    `numba` runtime splits row blocks over its threads)."""
    import tempfile
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np
    import onnxruntime as ort

    from spectralgrasp.bench import timed
    from spectralgrasp.perception.modeldir import export_onnx
    from spectralgrasp.perception.models.ours import OursNet, inference_module
    from spectralgrasp.perception.models.ours_kernel import OursKernel

    def median_s(fn) -> float:
        fn(x[:1000])  # warm-up (session start, compilation)
        return timed(lambda: fn(x), runs=runs, warmup=0)["median_s"]

    x = np.random.default_rng(0).standard_normal((n_pixels, n_features)).astype(np.float32)
    out = {}
    pool = ThreadPoolExecutor(2)
    for ch in WIDTHS:
        net = OursNet(n_features, 4, channels=ch).eval()
        with tempfile.TemporaryDirectory() as d:
            export_onnx(inference_module(net, n_features), Path(d) / "m.onnx", (n_features,))
            so = ort.SessionOptions()
            so.intra_op_num_threads, so.inter_op_num_threads = 2, 1
            sess = ort.InferenceSession(str(Path(d) / "m.onnx"), so, providers=["CPUExecutionProvider"])
        name = sess.get_inputs()[0].name
        kernel = OursKernel.from_state({k: v.numpy() for k, v in net.state_dict().items()}, n_features)

        def both_halves(a):
            h = len(a) // 2
            return list(pool.map(kernel, (a[:h], a[h:])))

        key = f"{ch[0]}/{ch[1]}"
        out[key] = {"onnx_s": median_s(lambda a: sess.run(None, {name: a})), "numba_s": median_s(both_halves)}
        print(
            f"channels {key}: {out[key]['onnx_s']:.3f} s per cube in ONNX Runtime, {out[key]['numba_s']:.3f} s "
            "in the numba kernel (network only)",
            flush=True,
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache/spectralgrasp/standard-10-seed0")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--recipes", default=",".join(n for n, _ in RECIPES), help="comma-separated recipe names")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--time-widths", action="store_true", help="only time the widths' networks and stop")
    a = ap.parse_args()
    if a.time_widths:
        time_widths()
        return
    unknown = set(a.recipes.split(",")) - {n for n, _ in RECIPES}
    if unknown:
        ap.error(f"--recipes: unknown {sorted(unknown)}; known: {', '.join(n for n, _ in RECIPES)}")
    recipes = [(n, kw) for n, kw in RECIPES if n in a.recipes.split(",")]

    import torch

    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import TrainConfig, fit_source_mnf, train_model

    torch.set_num_threads(1)
    _register_study_models()
    src = open_source(a.data)
    rows = []
    for seed in (int(s) for s in a.seeds.split(",")):
        mnf = fit_source_mnf(src, TrainConfig(model="ours", seed=seed))
        for name, kw in recipes:
            t0 = time.perf_counter()
            res = train_model(src, TrainConfig(**{"model": "ours", "seed": seed, **kw}), mnf=mnf)
            rows.append(
                {
                    "recipe": name,
                    "seed": seed,
                    "params": sum(p.numel() for p in res.model.parameters()),
                    "best_val_aa": res.fit.best_val_aa,
                    "best_epoch": res.fit.best_epoch,
                    "test_oa": res.test["oa"],
                    "train_s": round(time.perf_counter() - t0, 1),
                    "sample_counts": res.test["sample_counts"],
                }
            )
            print({k: v for k, v in rows[-1].items() if k != "sample_counts"}, flush=True)
    summary = {}
    for name, _ in recipes:
        val = [r["best_val_aa"] for r in rows if r["recipe"] == name]
        test = [r["test_oa"] for r in rows if r["recipe"] == name]
        summary[name] = {
            "val_aa_mean": statistics.fmean(val),
            "val_aa_sd": statistics.stdev(val) if len(val) > 1 else 0,
            "test_oa_mean": statistics.fmean(test),
            "test_oa_sd": statistics.stdev(test) if len(test) > 1 else 0,
        }
        print(name, {k: round(v, 4) for k, v in summary[name].items()}, flush=True)
    chosen = max(summary, key=lambda n: summary[n]["val_aa_mean"])
    print(f"chosen on validation: {chosen}")
    if a.json:
        from spectralgrasp.util_io import write_json

        write_json(
            a.json,
            {"data": str(a.data), "seeds": a.seeds, "runs": rows, "summary": summary, "chosen_on_validation": chosen},
        )


if __name__ == "__main__":
    main()
