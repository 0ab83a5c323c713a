"""The tables of docs/real-data.md, from saved `experiment classifiers` runs on a public scene.

    uv run python studies/real_data_tables.py out/ip/mnf_seed0.json out/ip/mnf_seed1.json out/ip/mnf_seed2.json

Reads runs that differ only in --seed (checked by `experiment classifier_seeds.combine`'s rules) and
prints, per model: OA per seed, mean ± sd, AA and kappa means, the mean 95 % interval over test pixels,
training time; then which networks fall below the SVM at every seed, on average, and ours against
the best network. Nothing is computed that the JSON files do not hold.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from spectralgrasp.experiments.classifiers import read_run


def _fmt(values: list[float], scale: float = 100.0, nd: int = 2) -> str:
    return " / ".join(f"{v * scale:.{nd}f}" for v in values)


def table(paths: list[Path]) -> str:
    runs = sorted((read_run(p) for p in paths), key=lambda r: r["seed"])
    seeds = [r["seed"] for r in runs]
    names = list(runs[0]["models"])
    for r in runs:
        if list(r["models"]) != names:
            raise SystemExit(f"seed {r['seed']}: models {list(r['models'])} differ from {names}")
    lines = [
        f"| model | features | OA % per seed {' / '.join(map(str, seeds))} | OA mean ± sd | AA % mean | kappa mean "
        "| 95 % CI over test pixels (seed mean) | train s (mean) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    mean: dict[str, float] = {}
    for n in names:
        ms = [r["models"][n] for r in runs]
        oa = [m["oa"] for m in ms]
        mean[n] = statistics.mean(oa)
        sd = statistics.stdev(oa) if len(oa) > 1 else float("nan")
        ci = [statistics.mean(m["oa_ci95"][i] for m in ms) for i in (0, 1)]
        lines.append(
            f"| {n} | {ms[0].get('features', '')} | {_fmt(oa)} | **{mean[n] * 100:.2f} ± {sd * 100:.2f}** | "
            f"{statistics.mean(m['aa'] for m in ms) * 100:.2f} | {statistics.mean(m['kappa'] for m in ms):.3f} | "
            f"[{ci[0] * 100:.1f}, {ci[1] * 100:.1f}] | {statistics.mean(m['train_s'] for m in ms):.0f} |"
        )
    out = ["\n".join(lines), ""]
    nets = [n for n in names if n not in ("svm", "rf")]
    for ref in ("svm", "rf"):
        if ref not in names:
            continue
        always = [n for n in nets if all(r["models"][n]["oa"] >= r["models"][ref]["oa"] for r in runs)]
        below = [n for n in nets if mean[n] < mean[ref]]
        out.append(
            f"- Networks at or above the {ref.upper()} in every seed: {', '.join(always) or 'none'}; "
            f"below it on the mean: {', '.join(below) or 'none'}."
        )
    if "ours" in nets and len(nets) > 1:
        best = max((n for n in nets if n != "ours"), key=mean.get)
        per = [(r["models"]["ours"]["oa"] - max(r["models"][n]["oa"] for n in nets if n != "ours")) * 100 for r in runs]
        out.append(
            f"- Ours minus the best other network's mean ({best}): {(mean['ours'] - mean[best]) * 100:+.2f} pp; "
            f"ours minus that seed's best other network: {', '.join(f'{v:+.2f}' for v in per)} pp."
        )
    commits = sorted({str(r.get("machine", {}).get("git_commit", "?")) for r in runs})
    out.append(f"- Runs: {', '.join(str(p) for p in paths)}; commit {', '.join(commits)}.")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    a = ap.parse_args()
    print(table(a.runs))


if __name__ == "__main__":
    main()
