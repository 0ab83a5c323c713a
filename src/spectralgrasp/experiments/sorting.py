"""The sorting experiment (paper, "Hyperspectral Guided Sorting Experiment"), in the simulated cell.

`spectralgrasp experiment sorting --scenario discrete|cluttered --sensor hsi|rgb --pieces 52 --trials 5
 --json out.json [--quick] [--perception model|oracle] [--model DIR] [--executor arm|kinematic]`

Procedure (per trial):
1. 52 black samples of the four fibres (13 each; docs/reference-data.md "Sorting: 52 black samples of those 4
   materials, 4 bins, 5 trials"), new physical samples every trial (world.scenes.make_samples).
2. They enter in batches that fit the field of view (`batch_size`, 13: a discrete layout with 10 mm
   gaps holds ~16-20 such pieces in the pick area), placed by world.scenes.make_scene in the trial's
   scenario (discrete: apart; cluttered: piles with overlaps).
3. Each batch is sorted by the loop (cell.loop.run_sorting): scan, perceive, pick, place, verify by
   the next scan, retries; the batch ends when the table is empty or nothing is pickable.
4. Success: the piece ends in its material's bin. Every piece ends with one outcome (loop.py).

Perception:
* `model` (default): perception.pipeline.perceive with a pixel classifier: HSI — the shipped default
  textile model (perception/default_model, the paper's network, trained on the full VNIR sensor), or
  a trained model `--model DIR`, or `--gaussian`: the Gaussian (PCA + QDA) baseline of
  perception.baselines fitted here on `train_scenes` scans of OTHER physical samples (never the
  trial's). RGB — the same pipeline reads an RGB render (sensors.RgbScanner) with a Gaussian
  classifier on log RGB fitted on renders of the training samples (no RGB network is shipped).
* `oracle`: the scene's ground truth (cell.oracle): an upper bound of the cell itself (cup, arm,
  physics, loop), reported as such.

Executor: `arm` — the simulated 6-axis arm (cell.sim_robot); `kinematic` — the cup alone moved
kinematically (no arm; faster, for checks). picks_per_hour is successful-or-not picks per hour of
simulated time (scan sweeps + perception wall time + arm motion, with the scan overlapped while the
arm is out of the field of view).

Camera (HSI): a network model reads the full VNIR camera (448 bands) it was trained on; the Gaussian
baseline reads the binned VNIR (sensors.binned_vnir: 56 bands, same optics and 512 px x 871 rows).
Both are the simulated PRISM; every scan after the first reuses the session's dark/white references.

`quick`: 1 trial of 13 pieces (one batch); HSI with the Gaussian baseline (2 training scans) unless
`--model` is given. A check of the plumbing, not the experiment.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, get_args

import numpy as np

from spectralgrasp.devices.cup import CUP_DIAMETER_MM
from spectralgrasp.errors import FieldError
from spectralgrasp.experiments.result import ExperimentResult
from spectralgrasp.util_io import atomic_path, write_json

Scenario = Literal["discrete", "cluttered"]
Sensor = Literal["hsi", "rgb"]
PerceptionKind = Literal["model", "oracle"]
Executor = Literal["arm", "kinematic"]
SCENARIOS: tuple[Scenario, ...] = get_args(Scenario)
SENSORS: tuple[Sensor, ...] = get_args(Sensor)
PERCEPTIONS: tuple[PerceptionKind, ...] = get_args(PerceptionKind)
EXECUTORS: tuple[Executor, ...] = get_args(Executor)
DYES = ("black",)
PAPER_NOTE = (
    "paper: discrete HSI near-perfect; cluttered HSI 27-45 % lower per textile; RGB discrete "
    "significantly lower (Fig. 'sorting results')"
)


@dataclass(frozen=True)
class SortingSetup:
    scenario: Scenario = "discrete"
    sensor: Sensor = "hsi"
    pieces: int = 52
    trials: int = 5
    seed: int = 0
    batch_size: int = 13
    perception: PerceptionKind = "model"
    model_dir: Path | None = None  # a trained model folder; None: the shipped default model
    gaussian: bool = False  # the Gaussian baseline, fitted here, instead of a trained network
    executor: Executor = "arm"
    train_scenes: int = 4
    quick: bool = False
    last_resort: bool = True  # cell.sensors.PerceptionPerceiver.last_resort: try what the decider left
    cup_diameter_mm: float = CUP_DIAMETER_MM  # the cell's cup; perception and the decider take it from the cell

    def __post_init__(self) -> None:
        for name, allowed in (
            ("scenario", SCENARIOS),
            ("sensor", SENSORS),
            ("perception", PERCEPTIONS),
            ("executor", EXECUTORS),
        ):
            if getattr(self, name) not in allowed:
                raise FieldError(
                    "experiment sorting",
                    name,
                    f"unknown {name} {getattr(self, name)!r}",
                    f"choose one of {list(allowed)}",
                )
        if self.model_dir is not None and str(self.model_dir) == "gaussian":
            raise FieldError(
                "experiment sorting",
                "model_dir",
                "'gaussian' is not a model folder",
                "ask for the Gaussian baseline with gaussian=True (--gaussian)",
            )
        if self.gaussian and self.model_dir is not None:
            raise FieldError(
                "experiment sorting", "gaussian", "a model folder and the Gaussian baseline both given", "give one"
            )
        if self.pieces < 1 or self.trials < 1 or self.batch_size < 1:
            raise FieldError("experiment sorting", "pieces/trials/batch_size", "must be >= 1")
        if not 0 < self.cup_diameter_mm < 200:  # a cup wider than the pieces' bins is a typo
            raise FieldError(
                "experiment sorting",
                "cup_diameter_mm",
                f"must be in (0, 200) mm, got {self.cup_diameter_mm}",
                "give the cup's outer diameter in millimetres (default 30)",
            )


def _fibres():
    from spectralgrasp.world.scenes import PAPER_FIBRES

    return PAPER_FIBRES


def trial_samples(setup: SortingSetup, trial: int):
    """`pieces` physical samples, the four fibres in turn (13 each for 52)."""
    from spectralgrasp.world.scenes import make_samples

    fibres = _fibres()
    per = math.ceil(setup.pieces / len(fibres))
    pool = make_samples(np.random.default_rng([setup.seed, trial, 0x5017]), fibres, DYES, per, prefix=f"T{trial}-")
    by_fibre = {f: [s for s in pool if s.fibre == f] for f in fibres}
    out = []
    k = 0
    while len(out) < setup.pieces:
        f = fibres[k % len(fibres)]
        if by_fibre[f]:
            out.append(by_fibre[f].pop(0))
        k += 1
    rng = np.random.default_rng([setup.seed, trial, 0xBA7C])
    return [out[i] for i in rng.permutation(len(out))]


def _uses_gaussian(setup: SortingSetup) -> bool:
    return setup.sensor == "rgb" or setup.gaussian or (setup.model_dir is None and setup.quick)


def make_scanner(setup: SortingSetup):
    from spectralgrasp.cell.sensors import HsiScanner, RgbScanner, binned_vnir

    if setup.sensor == "rgb":
        return RgbScanner(seed=setup.seed)
    # a trained model reads the camera it was trained on (the full VNIR); the fitted baseline reads
    # the binned VNIR (same optics and pixels, 56 bands), ~8 x cheaper to simulate
    return HsiScanner(seed=setup.seed, camera=binned_vnir() if _uses_gaussian(setup) else None)


def fit_classifier(
    setup: SortingSetup, scanner, progress: Callable[[str], None] | None = None, dyes: tuple[str, ...] = DYES
):
    """The Gaussian baseline, fitted on scans of training samples disjoint from every trial's.

    Labels are the fibres (the dye is a nuisance, as for the shipped model); each training scene
    holds 16 pieces of the four fibres in `dyes`."""
    from spectralgrasp.perception.baselines import GaussianPixelClassifier
    from spectralgrasp.world.scenes import make_samples, make_scene

    fibres = _fibres()
    labels = tuple(fibres)
    xs, ys = [], []
    rng = np.random.default_rng([setup.seed, 0x7A11])
    n_scenes = 2 if setup.quick else setup.train_scenes
    per = max(1, 4 // len(dyes))
    for k in range(n_scenes):
        samples = make_samples(np.random.default_rng([setup.seed, 0x7A11, k]), fibres, dyes, per, prefix=f"TRAIN{k}-")
        scene = make_scene(seed=10_000 + k, layout="discrete", samples=samples)
        cube, _ = scanner(scene)
        gt = scene.ground_truth(cube.x_mm, cube.y_mm)
        ok = (gt.instance_id >= 0) & np.asarray(cube.valid) & np.isfinite(cube.reflectance).all(-1)
        rr, cc = np.nonzero(ok)
        take = rng.choice(rr.size, min(rr.size, 20_000), replace=False)
        xs.append(cube.reflectance[rr[take], cc[take]])
        fib = [scene.pieces[int(i)].fibre for i in gt.instance_id[rr[take], cc[take]]]
        ys.append(np.array([labels.index(f) for f in fib]))
        if progress:
            progress(f"training scan {k + 1}/{n_scenes}")
    rgb = setup.sensor == "rgb"
    clf = GaussianPixelClassifier(n_components=None if rgb else 20, log_input=rgb)
    return clf.fit(np.concatenate(xs), np.concatenate(ys), labels, None if rgb else cube.wavelength_nm)


def make_executor(kind: str, cell):
    if kind == "kinematic":
        from spectralgrasp.cell.pick import KinematicToolExecutor

        return KinematicToolExecutor(cell.layout)
    from spectralgrasp.cell.arm_executor import ArmExecutor

    return ArmExecutor(cell)


def make_cell(scene, executor: str, cup_diameter_mm: float = CUP_DIAMETER_MM):
    from spectralgrasp.cell.cup import CupParams

    cup = CupParams(diameter_mm=cup_diameter_mm)
    if executor == "kinematic":
        from spectralgrasp.cell.sim_cell import SimCell

        return SimCell(scene, cup=cup)
    from spectralgrasp.cell.sim_robot import arm_cell

    return arm_cell(scene, cup=cup)


def make_perceiver(setup: SortingSetup, cell, classifier, bins: dict[str, str], feed):
    """The loop's perceiver for `setup`, sized for the cup `cell` carries."""
    from spectralgrasp.cell.oracle import OraclePerceiver
    from spectralgrasp.cell.sensors import PerceptionPerceiver

    if setup.perception == "oracle":
        return OraclePerceiver(lambda: feed.scene, bins, cell.cup_params.radius_mm)
    return PerceptionPerceiver(classifier, bins, cell.cup_params.radius_mm, last_resort=setup.last_resort)


def run_batch(
    scene,
    setup: SortingSetup,
    scanner,
    classifier,
    bins: dict[str, str],
    loop_config=None,
    record_path: Path | None = None,
):
    """One batch in the cell; with `record_path`, the run record (MCAP, records.writer) is written there."""
    from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
    from spectralgrasp.records.writer import RunRecorder

    cell = make_cell(scene, setup.executor, setup.cup_diameter_mm)
    cell.settle(0.5)
    feed = ScanFeed()
    perceiver = make_perceiver(setup, cell, classifier, bins, feed)
    scan = None if setup.perception == "oracle" else scanner
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in setup.__dict__.items()}
    recorder = RunRecorder(record_path, {"sorting": settings}, cell, bins) if record_path is not None else None
    try:
        result = run_sorting(
            cell,
            perceiver,
            make_executor(setup.executor, cell),
            bins,
            scanner=scan,
            feed=feed,
            config=loop_config or LoopConfig(),
            recorder=recorder,
        )
    finally:
        if recorder is not None:
            recorder.close()
    return cell, result


def _mean_std(v: list[float]) -> tuple[float, float]:
    a = np.asarray(v, float)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def run(
    setup: SortingSetup, progress: Callable[[str], None] | None = None, record_dir: Path | None = None
) -> ExperimentResult:
    """The experiment; with `record_dir`, one run record per batch there (trial{t}_batch{b}.mcap)."""
    from spectralgrasp.cell.layout import CellLayout, fibre_bins
    from spectralgrasp.cell.loop import FAILURE_CAUSES
    from spectralgrasp.world.scenes import make_scene

    t_wall = time.perf_counter()
    if setup.quick:
        setup = SortingSetup(**{**setup.__dict__, "trials": 1, "pieces": min(setup.pieces, 13)})
    bins = fibre_bins(CellLayout())
    fibres = _fibres()
    scanner = make_scanner(setup) if setup.perception == "model" else None
    classifier = None
    classifier_name = "oracle (ground truth): an upper bound, no classifier"
    if setup.perception == "model":
        if not _uses_gaussian(setup):
            from spectralgrasp.perception.classify import load_classifier

            classifier = load_classifier(setup.model_dir)  # None: the shipped default textile model
            classifier_name = (
                f"trained model {setup.model_dir}"
                if setup.model_dir
                else "the shipped default textile model (perception/default_model: 'ours', full VNIR sensor)"
            )
        else:
            classifier = fit_classifier(setup, scanner, progress)
            classifier_name = (
                f"Gaussian baseline (perception.baselines, {'RGB, log input' if setup.sensor == 'rgb' else 'PCA 20 + QDA'}) "
                f"fitted on {2 if setup.quick else setup.train_scenes} scans of other samples"
            )
    per_trial = []
    failures = {c: 0 for c in FAILURE_CAUSES}
    accounted = True
    n_picks, sim_s = 0, 0.0
    for trial in range(setup.trials):
        samples = trial_samples(setup, trial)
        outcomes, stops, t_sim, picks = [], [], 0.0, 0
        for b in range(0, len(samples), setup.batch_size):
            batch = samples[b : b + setup.batch_size]
            scene = make_scene(
                seed=setup.seed * 1000 + trial * 50 + b // setup.batch_size, layout=setup.scenario, samples=batch
            )
            rec = None if record_dir is None else Path(record_dir) / f"trial{trial}_batch{b // setup.batch_size}.mcap"
            cell, res = run_batch(scene, setup, scanner, classifier, bins, record_path=rec)
            accounted &= res.accounted_for and len(res.pieces) == len(batch)
            outcomes += res.pieces
            stops.append(res.stop_reason)
            t_sim += res.sim_time_s
            picks += sum(1 for r in res.picks if r.ok)
            for k, v in res.failures().items():
                failures[k] += v
            if progress:
                progress(
                    f"trial {trial + 1}/{setup.trials}, batch {b // setup.batch_size + 1}: "
                    f"{res.n_success}/{len(batch)} in their bins ({res.stop_reason})"
                )
        n_picks += picks
        sim_s += t_sim
        rate = {
            f: (sum(o.success for o in outcomes if o.fibre == f) / max(1, sum(o.fibre == f for o in outcomes)))
            for f in fibres
        }
        per_trial.append(
            {
                "trial": trial,
                "success_rate": sum(o.success for o in outcomes) / len(outcomes),
                "per_material": rate,
                "picks": picks,
                "sim_time_s": round(t_sim, 2),
                "stop_reasons": stops,
                "outcomes": [
                    {
                        "sample": o.sample_id,
                        "fibre": o.fibre,
                        "where": o.where,
                        "success": o.success,
                        "cause": o.cause,
                        "detail": o.detail,
                    }
                    for o in outcomes
                ],
            }
        )
    m, s = _mean_std([t["success_rate"] for t in per_trial])
    per_material = {}
    for f in fibres:
        fm, fs = _mean_std([t["per_material"][f] for t in per_trial])
        per_material[f] = {
            "success_rate_mean": fm,
            "success_rate_std": fs,
            "per_trial": [t["per_material"][f] for t in per_trial],
        }
    figures = {
        "scenario": setup.scenario,
        "sensor": setup.sensor,
        "pieces": setup.pieces,
        "trials": setup.trials,
        "overall": {"success_rate_mean": m, "success_rate_std": s},
        "per_material": per_material,
        "picks_per_hour": 3600.0 * n_picks / sim_s if sim_s > 0 else 0.0,
        "failures": failures,
        "accounted_for": bool(accounted),
        "perception": setup.perception,
        "classifier": classifier_name,
        "camera": (
            getattr(getattr(scanner, "camera", None), "name", None)
            or ("RGB render" if setup.sensor == "rgb" else "VNIR")
        )
        if scanner is not None
        else "none (oracle reads the ground truth)",
        "executor": "6-axis arm (MuJoCo, LQT + IK)" if setup.executor == "arm" else "kinematic cup, no arm",
        "batch_size": setup.batch_size,
        "seed": setup.seed,
        "quick": setup.quick,
        "last_resort": setup.last_resort,
        "cup_diameter_mm": setup.cup_diameter_mm,
        "sim_time_s": round(sim_s, 2),
        "wall_time_s": round(time.perf_counter() - t_wall, 1),
        "paper": PAPER_NOTE,
        "per_trial": per_trial,
    }
    return ExperimentResult("sorting", figures)


def plot(results: list[dict[str, Any]], path: Path) -> None:
    """Per material, each condition's mean +- std band and mean line (the paper's sorting figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fibres = [f for f in ("wool", "acetate", "linen", "silk") if f in results[0]["per_material"]]
    fig, ax = plt.subplots(figsize=(2.2 + 1.6 * len(fibres), 3.6), dpi=120)
    width = 0.8 / max(1, len(results))
    colours = ["#2b6cb0", "#c05621", "#2f855a", "#805ad5"]
    for k, r in enumerate(results):
        name = f"{r['scenario']} / {r['sensor'].upper()}" + (" (oracle)" if r.get("perception") == "oracle" else "")
        for j, f in enumerate(fibres):
            pm = r["per_material"][f]
            x = j - 0.4 + width * (k + 0.5)
            lo, hi = pm["success_rate_mean"] - pm["success_rate_std"], pm["success_rate_mean"] + pm["success_rate_std"]
            ax.fill_between(
                [x - width * 0.45, x + width * 0.45],
                [100 * lo] * 2,
                [100 * min(hi, 1.0)] * 2,
                color=colours[k % 4],
                alpha=0.3,
                lw=0,
                label=name if j == 0 else None,
            )
            ax.plot(
                [x - width * 0.45, x + width * 0.45], [100 * pm["success_rate_mean"]] * 2, color=colours[k % 4], lw=2
            )
            ax.scatter(
                [x] * len(pm["per_trial"]), [100 * v for v in pm["per_trial"]], s=8, color=colours[k % 4], zorder=3
            )
    ax.set_xticks(range(len(fibres)))
    ax.set_xticklabels([f.capitalize() for f in fibres])
    ax.set_ylabel("sorting success (%)")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"Sorting, {results[0]['pieces']} pieces x {results[0]['trials']} trials", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def run_and_write(
    setup: SortingSetup, json_path: Path, compare: list[Path] = (), progress=None, record_dir: Path | None = None
) -> ExperimentResult:
    import json

    result = run(setup, progress, record_dir)
    write_json(json_path, result)
    others = [json.loads(Path(p).read_text()) for p in compare]
    plot([result.to_json()] + others, Path(json_path).with_suffix(".png"))
    return dataclasses.replace(result, json_path=Path(json_path))
