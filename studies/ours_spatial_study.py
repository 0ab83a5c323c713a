"""Would a little spatial context close ours' gap to Mei et al.? Asked on the validation split only.

    uv run --frozen python studies/ours_spatial_study.py [--data DATASET] [--json out.json]

In the classifier comparison (docs/perception-classifiers.md) Mei et al. 2019, the best model, sees
a 5 x 5 patch; the three spectrum-only models lie within 0.6 pp of each other and 1.2-1.8 pp below
it. This study trains, on the standard simulated dataset and one MNF fitted once on its training
pixels (as the experiment does), our network unchanged on three spatial inputs, and Mei et al. and
ours as they are beside them:

  ours, p x p mean   the mean MNF spectrum of the p x p neighbourhood (p = 3, 5), then ours
  ours, centre + 5x5 the centre spectrum and the 5 x 5 mean as two input channels of ours' first
                     convolution

Reported: the best validation AA (what early stopping keeps) and its epoch. The test split is not
read unless `--test` is given (once a variant has been chosen on validation); then each run's test
OA, and per physical piece its correct and total test pixels, from which a paired bootstrap over
pieces gives the 95 % interval of each run's OA minus the first run's: pixels of one piece are not
independent, so this interval, not the per-pixel one, says whether a gap is more than which pieces
happen to be in the test split. These variants are not registered models; the study only says
whether one is worth building.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def _variants():
    import torch
    from torch import nn

    from spectralgrasp.perception.models import ModelSpec
    from spectralgrasp.perception.models.ours import CHANNELS, KERNEL

    class OursOnPatch(nn.Module):
        """Ours (Conv1d -> MaxPool1d -> ReLU -> BatchNorm1d, x2, Linear) on one or two spectra made
        from a (k, p, p) patch: its mean, or its centre and its mean as two channels."""

        def __init__(self, n_features: int, n_classes: int, two_channel: bool):
            super().__init__()
            self.two_channel = two_channel
            layers, c_in, length = [], 2 if two_channel else 1, n_features
            for c in CHANNELS:
                layers += [
                    nn.Conv1d(c_in, c, KERNEL, padding=KERNEL // 2),
                    nn.MaxPool1d(2),
                    nn.ReLU(),
                    nn.BatchNorm1d(c),
                ]
                c_in, length = c, length // 2
            self.features = nn.Sequential(*layers)
            self.head = nn.Linear(c_in * length, n_classes)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            mean = x.mean(dim=(2, 3))
            if self.two_channel:
                p = x.shape[2] // 2
                h = torch.stack([x[:, :, p, p], mean], dim=1)
            else:
                h = mean.unsqueeze(1)
            return self.head(self.features(h).flatten(1))

    def spec(name, p, two):
        return ModelSpec(name, "patch", p, "study", lambda k, c: OursOnPatch(k, c, two), name)

    return {
        "ours_mean3": spec("ours_mean3", 3, False),
        "ours_mean5": spec("ours_mean5", 5, False),
        "ours_centre_mean5": spec("ours_centre_mean5", 5, True),
    }


RUNS = (
    ("ours, as it is", "ours"),
    ("ours, 3 x 3 mean", "ours_mean3"),
    ("ours, 5 x 5 mean", "ours_mean5"),
    ("ours, centre + 5 x 5 mean", "ours_centre_mean5"),
    ("mei2019, as it is", "mei2019"),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache/spectralgrasp/standard-10-seed0")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--only", action="append", default=None, help="run only these model names")
    ap.add_argument(
        "--test",
        action="store_true",
        help="also score the runs on the test split (once a variant has been chosen on validation)",
    )
    a = ap.parse_args()

    import torch
    from classifier_new_samples import by_sample, piece_counts  # tools/, beside this script

    import spectralgrasp.perception.models as models
    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import (
        TrainConfig,
        fit_source_mnf,
        paired_sample_bootstrap_ci,
        torch_run,
        train_model,
    )

    registered = models._specs
    extra = _variants()
    models._specs = lambda: {**registered(), **extra}  # study-only names, never saved

    torch.set_num_threads(1)
    src = open_source(a.data)
    mnf = fit_source_mnf(src, TrainConfig())
    rows = []
    for label, name in RUNS:
        if a.only and name not in a.only:
            continue
        t0 = time.perf_counter()
        res = train_model(src, TrainConfig(model=name), mnf=mnf, evaluate_test=a.test)
        rows.append(
            {
                "run": label,
                "model": name,
                "best_val_aa": round(res.fit.best_val_aa, 4),
                "best_epoch": res.fit.best_epoch,
                "train_s": round(time.perf_counter() - t0, 1),
            }
        )
        if a.test:
            spec = models.get_spec(name)
            counts, _ = piece_counts(
                src.images["test"], mnf, torch_run(res.model), len(src.labels), spec.input, spec.patch_px
            )
            rows[-1]["test"] = {k: res.test[k] for k in ("oa", "aa", "kappa", "oa_ci95")}
            if rows[0].get("pieces"):
                rows[-1]["test"]["oa_minus_first_ci95_by_piece"] = paired_sample_bootstrap_ci(rows[0]["pieces"], counts)
                rows[-1]["test"]["oa_minus_first_ci95_by_sample"] = paired_sample_bootstrap_ci(
                    by_sample(rows[0]["pieces"], src.images["test"]), by_sample(counts, src.images["test"])
                )
            rows[-1]["pieces"] = counts
        print({k: v for k, v in rows[-1].items() if k != "pieces"}, flush=True)
    if a.json:
        from spectralgrasp.util_io import write_json

        write_json(a.json, {"data": str(a.data), "mnf_components": mnf.n_components, "runs": rows})


if __name__ == "__main__":
    main()
