"""The models a finished `experiment classifiers` run saved, scored on datasets of new physical samples
(no training), in the run's own format, so that `experiment classifiers-seeds` can combine seeds.

    uv run --frozen python studies/classifier_run_new_samples.py RUN.json --new NEW7 --new NEW8 --new NEW9 -o OUT.json
    uv run --frozen spectralgrasp experiment classifiers-seeds OUT_seed*.json --json seeds_new.json

`experiment classifiers --new-samples` does the same inside a run (it retrains). This reads the models
from the run's `<RUN>_models/` folder (what the run wrote and trained) and scores each, as the
experiment does (its torch model, `score_new_samples`), on every labelled pixel of the new datasets,
checked by the experiment's `new_sample_images` to share no sample with the run's data or with each
other. OUT has the run's fields with each model's test figures (oa, aa, kappa, sample_counts) replaced
by the pooled new-sample figures, `split` naming the new datasets and `scored_from` the run; the times
and parameter counts are the run's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="a JSON file written by `experiment classifiers --json`")
    ap.add_argument("--new", type=Path, action="append", required=True, help="a dataset of new samples (repeat)")
    ap.add_argument("-o", "--out", type=Path, required=True)
    a = ap.parse_args()

    import torch

    from spectralgrasp.experiments.classifiers import new_sample_images, read_run, score_new_samples
    from spectralgrasp.perception.modeldir import ModelDir
    from spectralgrasp.perception.models import get_spec
    from spectralgrasp.perception.pixels import open_source
    from spectralgrasp.perception.train import torch_run
    from spectralgrasp.util_io import write_json

    torch.set_num_threads(2)
    run = read_run(a.run)
    data = Path(run["data"]["path"])
    source = open_source(data)
    sets = [(p, new_sample_images(source, data, p, tuple(a.new[:i]))) for i, p in enumerate(a.new)]
    models = {}
    for name, m in run["models"].items():
        t0 = time.perf_counter()
        md = ModelDir.load(a.run.parent / (a.run.stem + "_models") / name)
        spec = get_spec(name)
        e = score_new_samples(sets, md.mnf, torch_run(md.torch_model()), len(md.labels), spec.input, spec.patch_px)
        models[name] = {
            **{k: m[k] for k in ("train_s", "infer_s_per_image", "pixels_per_s", "params", "best_epoch")},
            **{k: e[k] for k in ("oa", "aa", "kappa", "oa_ci95", "oa_ci95_by_sample", "n_samples", "sample_counts")},
        }
        print(
            f"{name}: OA {e['oa']:.4f} on {e['n_samples']} new samples ({time.perf_counter() - t0:.0f} s)", flush=True
        )
    out = {
        **run,
        "models": models,
        "scored_from": str(a.run),
        "split": {"kind": "new physical samples (every labelled pixel)", "datasets": [str(p) for p in a.new]},
    }
    out.pop("summary", None)
    write_json(a.out, out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
