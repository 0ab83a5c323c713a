"""How perception sees one batch of the sorting experiment: segments per piece, labels, suction.

    uv run --frozen python studies/sorting_batch_perceive.py --trial 1 --sample T1-08-005 [--scenario discrete]

Re-makes the scene of the batch that holds the sample (experiments.sorting: same seeds, so the same
pieces in the same places before the first pick), scans it with the experiment's simulated PRISM,
runs `perceive` with the shipped model and prints, for the sample's piece, which segments cover it
and what perception made of each (label, confidence, area, suction point or why none). It shows the
table as the first scan of the batch saw it, not after earlier picks moved anything.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def main() -> None:
    from spectralgrasp.experiments.sorting import SortingSetup, make_scanner, trial_samples
    from spectralgrasp.perception.classify import load_classifier
    from spectralgrasp.perception.pipeline import perceive
    from spectralgrasp.world.scenes import make_scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trial", type=int, required=True)
    ap.add_argument("--sample", required=True)
    ap.add_argument("--scenario", default="discrete")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    setup = SortingSetup(scenario=a.scenario, seed=a.seed)
    samples = trial_samples(setup, a.trial)
    starts = [
        b
        for b in range(0, len(samples), setup.batch_size)
        if any(s.sample_id == a.sample for s in samples[b : b + setup.batch_size])
    ]
    if not starts:
        sys.exit(f"sample {a.sample} is not in trial {a.trial}")
    b = starts[0]
    scene = make_scene(
        seed=setup.seed * 1000 + a.trial * 50 + b // setup.batch_size,
        layout=a.scenario,
        samples=samples[b : b + setup.batch_size],
    )
    cube, _ = make_scanner(setup)(scene)
    gt = scene.ground_truth(cube.x_mm, cube.y_mm)
    i = next(k for k, p in enumerate(scene.pieces) if p.sample_id == a.sample)
    p = perceive(cube, load_classifier(None))
    m = gt.instance_id == i
    ids, counts = np.unique(p.labels[m], return_counts=True)
    print(
        f"{a.sample} ({scene.pieces[i].fibre}, folded {scene.pieces[i].folded}): batch {b // setup.batch_size + 1}, "
        f"{int(m.sum())} px visible; segments over it (0 = table): {dict(zip(ids.tolist(), counts.tolist()))}"
    )
    for o in p.objects:
        if o.object_id in ids:
            where = f"suction at {o.suction[0].xy_mm}" if o.suction else o.reason
            print(f"  object {o.object_id}: {o.label} ({o.confidence:.2f}), {o.area_mm2:.0f} mm2; {where}")


if __name__ == "__main__":
    main()
