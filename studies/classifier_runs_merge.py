"""One comparison from two `experiment classifiers` runs of the same seed, when only some models changed.

    uv run --frozen python studies/classifier_runs_merge.py UPDATE.json BASE.json -o OUT.json \
        [--changed ours] [--new-base BASE_NEW.json --new-out OUT_NEW.json]

Why: after a change to one model (ours' input standardisation) the other models' training
is untouched, and a full five-model run per seed costs ~10-20 min of the 2-core machine. UPDATE is a
run of the changed model(s) (`--changed`, default ours) plus at least one unchanged one
(`--models ours,li2017`); BASE a full run of the same seed from before. OUT has UPDATE's models and BASE's others, `merged_from` naming which
file each came from; `experiment classifiers-seeds` combines such files like any run.

Refused unless the two runs are the same comparison: same data, split, labels, seed, quick, image
and MNF, and every unchanged model in both gives the same test figures (OA, AA, kappa, per-sample
counts) in both: it was trained the same way, so the runs' conditions agree. The times of a merged file come
from two runs (two phases of a shared machine): compare ours with a model of the same run (Li).

With --new-base (a file of `studies/classifier_run_new_samples.py` for BASE) and UPDATE run with
`--new-samples`, OUT_NEW is the same merge of the new-sample figures, in that tool's format; a model
in both, unchanged, must give the same new-sample figures too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

SAME = ("data", "split", "labels", "seed", "quick", "image")  # top-level fields both runs must share
FIGURES = ("oa", "aa", "kappa", "sample_counts")  # per shared model
NEW_FIELDS = ("oa", "aa", "kappa", "oa_ci95", "oa_ci95_by_sample", "n_samples", "sample_counts")
RUN_FIELDS = ("train_s", "infer_s_per_image", "pixels_per_s", "params", "best_epoch")


def _refuse(msg: str) -> None:
    sys.exit(f"classifier_runs_merge: {msg}")


def _check_same(update: dict, base: dict, update_name: str, base_name: str, fields=SAME) -> None:
    for f in fields:
        if update.get(f) != base.get(f):
            _refuse(f"{update_name} and {base_name} differ in `{f}`: not the same comparison")
    for f in ("n_components", "rule"):
        if (update.get("mnf") or {}).get(f) != (base.get("mnf") or {}).get(f):
            _refuse(f"{update_name} and {base_name} differ in `mnf.{f}`: not the same comparison")


def _check_shared(update_models: dict, base_models: dict, changed, fields, where: str) -> list[str]:
    missing = [n for n in changed if n not in update_models]
    if missing:
        _refuse(f"the update has no {missing}, named as changed")
    shared = sorted((set(update_models) & set(base_models)) - set(changed))
    if not shared:
        _refuse(
            f"no unchanged model in both runs{where}: nothing shows their conditions agree (run UPDATE with an unchanged "
            "model too, e.g. --models ours,li2017)"
        )
    for n in shared:
        for f in fields:
            if update_models[n].get(f) != base_models[n].get(f):
                _refuse(f"model {n} gives another `{f}` in the two runs{where}: they were not trained alike")
    return shared


def merge(update: dict, base: dict, update_name: str, base_name: str, changed=("ours",)) -> dict:
    _check_same(update, base, update_name, base_name)
    _check_shared(update["models"], base["models"], changed, FIGURES, "")
    models = {**{n: m for n, m in base["models"].items() if n not in update["models"]}, **update["models"]}
    order = [n for n in base["models"]] + [n for n in update["models"] if n not in base["models"]]
    out = {
        **update,
        "models": {n: models[n] for n in order},
        "merged_from": {n: update_name if n in update["models"] else base_name for n in order},
    }
    out.pop("summary", None)  # the run's summary was over its own models only
    return out


def merge_new(update: dict, base_new: dict, update_name: str, base_new_name: str, changed=("ours",)) -> dict:
    """The new-sample figures of UPDATE's models (scored inside the run) and BASE_NEW's others."""
    missing = [n for n, m in update["models"].items() if "new_samples" not in m]
    if missing:
        _refuse(f"{update_name} has no new-sample figures for {missing}: run it with --new-samples")
    paths = [str(p) for p in update["summary"]["new_samples"]["paths"]]
    if paths != list(base_new["split"].get("datasets", [])):
        _refuse(f"{update_name} scored new samples {paths}, {base_new_name} {base_new['split'].get('datasets')}")
    _check_same(update, base_new, update_name, base_new_name, fields=("data", "labels", "seed", "quick"))
    upd = {
        n: {**{k: m[k] for k in RUN_FIELDS}, **{k: m["new_samples"][k] for k in NEW_FIELDS}}
        for n, m in update["models"].items()
    }
    _check_shared(upd, base_new["models"], changed, NEW_FIELDS, " on the new samples")
    order = list(base_new["models"]) + [n for n in upd if n not in base_new["models"]]
    models = {n: upd[n] if n in upd else base_new["models"][n] for n in order}
    out = {
        **base_new,
        "models": models,
        "machine": update.get("machine"),
        "scored_from": update_name,
        "merged_from": {n: update_name if n in upd else base_new_name for n in order},
    }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("update", type=Path, help="the run with the changed model(s) and at least one unchanged one")
    ap.add_argument("base", type=Path, help="a full run of the same seed from before the change")
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--changed", default="ours", help="comma-separated: the models whose code changed")
    ap.add_argument("--new-base", type=Path, help="BASE's new-sample file (studies/classifier_run_new_samples.py)")
    ap.add_argument("--new-out", type=Path, help="where the merged new-sample figures go (with --new-base)")
    a = ap.parse_args()
    if (a.new_base is None) != (a.new_out is None):
        ap.error("--new-base and --new-out go together")

    from spectralgrasp.experiments.classifiers import read_run
    from spectralgrasp.util_io import write_json

    update, base = read_run(a.update), read_run(a.base)
    changed = tuple(n for n in a.changed.split(",") if n)
    write_json(a.out, merge(update, base, str(a.update), str(a.base), changed))
    print(f"wrote {a.out}")
    if a.new_base is not None:
        write_json(a.new_out, merge_new(update, read_run(a.new_base), str(a.update), str(a.new_base), changed))
        print(f"wrote {a.new_out}")


if __name__ == "__main__":
    main()
