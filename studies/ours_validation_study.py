"""Does our model's validation accuracy respond to simple training changes? (The test split is not used.)

    uv run --frozen python studies/ours_validation_study.py [--data DATASET] [--json out.json]

On the standard simulated dataset (`experiment classifiers`' default), one MNF fitted once on the
training pixels (the SNR rule, as the experiment does), then `ours` trained with the default
TrainConfig and with one change at a time (weight decay 1e-3 and 1e-2, learning rate 5e-4), and Hu
et al. 2015 with its defaults beside it. Reported: the best validation AA (what early stopping keeps)
and its epoch. A question for the 1.45 pp gap to Mei et al. in the comparison: is ours' early peak
(epoch 1) overfitting that regularisation would cure? Figures: docs/perception-classifiers.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

RUNS = (
    ("ours, defaults", {}),
    ("ours, weight decay 1e-3", {"weight_decay": 1e-3}),
    ("ours, weight decay 1e-2", {"weight_decay": 1e-2}),
    ("ours, lr 5e-4", {"lr": 5e-4}),
    ("hu2015, defaults", {"model": "hu2015"}),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache/spectralgrasp/standard-10-seed0")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()

    import torch

    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import TrainConfig, fit_source_mnf, train_model

    torch.set_num_threads(1)
    src = open_source(a.data)
    mnf = fit_source_mnf(src, TrainConfig())
    rows = []
    for name, kw in RUNS:
        t0 = time.perf_counter()
        res = train_model(src, TrainConfig(**{"model": "ours", **kw}), mnf=mnf, evaluate_test=False)
        rows.append(
            {
                "run": name,
                "best_val_aa": res.fit.best_val_aa,
                "best_epoch": res.fit.best_epoch,
                "train_s": round(time.perf_counter() - t0, 1),
            }
        )
        print(rows[-1], flush=True)
    if a.json:
        from spectralgrasp.util_io import write_json

        write_json(a.json, {"data": str(a.data), "mnf_components": mnf.n_components, "runs": rows})


if __name__ == "__main__":
    main()
