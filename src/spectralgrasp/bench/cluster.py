"""Benchmarks of the scale-out paths (docs/cluster.md).

`dataset_generate_parallel`: scenes per minute of `dataset make` in-process and on a local Ray
cluster (LocalRayHead: `ray start --head` on loopback) with 1 and with 2 worker slots, for the same
plan. Every configuration first makes a small warm-up dataset of quick scenes (imports, numba's
cache, Ray's worker processes; numba compiles per type, not per size), then one timed dataset of
`n_scenes`. The Ray figure is the whole
`make_dataset_ray` call with the driver already connected: the serial first scene (it records the
session's dark/white references), the fan-out, the driver's checks and the manifest. Reported
beside it: the first scene alone (the serial part) and the per-scene time of the fan-out, which is
what N workers divide. Head start-up and connection are reported separately (paid once per
cluster / per command, not per scene). On a shared machine the wall times follow the load
(`load_avg_1min`, before and after each timed run); the CPU seconds per scene (in-process: the
whole process, all numba threads; Ray: inside each task) do not, and are what a quiet N-core
node divides.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from spectralgrasp.bench import benchmark


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def _in_process(root: Path, n_scenes: int, quick: bool, seed: int) -> dict[str, Any]:
    from spectralgrasp.datasets.make import make_dataset

    make_dataset(root / "warm", n_scenes=1, seed=seed + 1, quick=True)
    load0 = _load()
    t0, c0 = time.perf_counter(), time.process_time()
    make_dataset(root / "single", n_scenes=n_scenes, seed=seed, quick=quick)
    total_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    return {
        "total_s": total_s,
        "scenes_per_min": n_scenes / total_s * 60.0,
        "cpu_s_per_scene": cpu_s / n_scenes,
        "load_avg_1min": [load0, _load()],
    }


def _on_ray(root: Path, workers: int, n_scenes: int, quick: bool, seed: int) -> dict[str, Any]:
    from spectralgrasp.cluster.datasets import make_dataset_ray
    from spectralgrasp.cluster.ray_runtime import LocalRayHead, import_ray

    with LocalRayHead(num_cpus=workers, object_store_bytes=200_000_000) as head:
        ray = import_ray()
        t0 = time.perf_counter()
        ray.init(address=head.address, logging_level="WARNING", log_to_driver=False)
        connect_s = time.perf_counter() - t0
        try:
            make_dataset_ray(root / f"warm{workers}", max(2, workers + 1), seed + 1, quick=True, address=head.address)
            stamps: list[float] = []
            info: dict[int, dict[str, Any]] = {}
            load0 = _load()
            wall0, t0 = time.time(), time.perf_counter()
            make_dataset_ray(
                root / f"ray{workers}",
                n_scenes,
                seed,
                quick=quick,
                address=head.address,
                progress=lambda done, total, sid: stamps.append(time.perf_counter()),
                task_info=info,
            )
            total_s = time.perf_counter() - t0
            load1 = _load()
        finally:
            ray.shutdown()
    first_s = stamps[0] - t0
    fan_out_s = stamps[-1] - stamps[0]
    return {
        "workers": workers,
        "total_s": total_s,
        "scenes_per_min": n_scenes / total_s * 60.0,
        "first_scene_s": first_s,
        "fan_out_s": fan_out_s,
        "fan_out_s_per_scene": fan_out_s / max(n_scenes - 1, 1),
        "task_wall_s_median": statistics.median(v["wall_s"] for v in info.values()),
        "task_cpu_s_median": statistics.median(v["cpu_s"] for v in info.values()),
        "task_cpu_s_sum": sum(v["cpu_s"] for v in info.values()),
        "task_wall_s_max": max(v["wall_s"] for v in info.values()),
        "head_startup_s": head.startup_s,
        "connect_s": connect_s,
        "load_avg_1min": [load0, load1],
        # per scene: worker pid, start and end (s after the call began), task CPU s
        "timeline": [
            [v["pid"], round(v["started_at"] - wall0, 3), round(v["ended_at"] - wall0, 3), round(v["cpu_s"], 3)]
            for _, v in sorted(info.items())
        ],
    }


def _same_bytes(a: Path, b: Path) -> bool:
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    return fa == fb and all((a / f).read_bytes() == (b / f).read_bytes() for f in fa)


@benchmark("dataset_generate_parallel")
def dataset_generate_parallel(
    n_scenes: int = 8, quick: bool = True, workers: tuple[int, ...] = (1, 2), seed: int = 0
) -> dict[str, Any]:
    root = Path(tempfile.mkdtemp(prefix="sg-bench-cluster-"))
    try:
        single = _in_process(root, n_scenes, quick, seed)
        ray_runs = [_on_ray(root, w, n_scenes, quick, seed) for w in workers]
        identical = all(_same_bytes(root / "single", root / f"ray{w}") for w in workers)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    by_w = {r["workers"]: r for r in ray_runs}
    out: dict[str, Any] = {
        "n_scenes": n_scenes,
        "quick": quick,
        "cores": os.cpu_count(),
        "in_process": single,
        "ray": ray_runs,
        "identical_to_in_process": identical,
        # timed() keys, for the bench table: the Ray run with the most workers
        "median_s": ray_runs[-1]["total_s"],
        "min_s": ray_runs[-1]["total_s"],
        "max_s": ray_runs[-1]["total_s"],
        "runs": 1,
    }
    for w, r in by_w.items():
        out[f"speedup_ray{w}_vs_in_process"] = single["total_s"] / r["total_s"]
    if 1 in by_w and len(by_w) > 1:
        w = max(by_w)
        out[f"fan_out_speedup_{w}_vs_1_workers"] = by_w[1]["fan_out_s_per_scene"] / by_w[w]["fan_out_s_per_scene"]
    return out


def _train_cmd(processes: int) -> list[str]:
    import sys

    exe = str(Path(sys.executable).with_name("spectralgrasp"))
    if processes == 1:
        return [exe]
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(processes), exe]


@benchmark("train_ddp")
def train_ddp(
    processes: tuple[int, ...] = (1, 2), n_scenes: int = 5, seed: int = 0, model: str = "ours"
) -> dict[str, Any]:
    """`spectralgrasp train --quick --model MODEL` on a quick-sensor dataset of `n_scenes` simulated scenes,
    as one process and under `torchrun --standalone --nproc_per_node N` (gloo, 1 torch thread per
    process). Timed: the whole command (wall_s: start-up, MNF, pixel pools, training, rank 0's test
    evaluation and model dir) and the training loop alone (fit_s, rank 0's `train_s`)."""
    import json
    import subprocess

    from spectralgrasp.datasets.make import make_dataset

    root = Path(tempfile.mkdtemp(prefix="sg-bench-ddp-"))
    try:
        make_dataset(root / "ds", n_scenes=n_scenes, seed=seed, quick=True, rgb=False)
        env = dict(os.environ, OMP_NUM_THREADS="1")
        for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
            env.pop(k, None)
        runs = []
        for n in processes:
            out = root / f"model{n}"
            load0 = _load()
            t0 = time.perf_counter()
            r = subprocess.run(
                _train_cmd(n)
                + [
                    "train",
                    "--model",
                    model,
                    "--data",
                    str(root / "ds"),
                    "-o",
                    str(out),
                    "--quick",
                    "--seed",
                    str(seed),
                    "--threads",
                    "1",
                ],
                env=env,
                capture_output=True,
                text=True,
            )
            wall = time.perf_counter() - t0
            if r.returncode != 0:
                raise RuntimeError(f"train with {n} processes failed:\n{r.stderr[-3000:]}")
            cfg = json.loads((out / "config.json").read_text())
            runs.append(
                {
                    "processes": n,
                    "wall_s": wall,
                    "fit_s": cfg["train_s"],
                    "test_oa": cfg["test"]["oa"],
                    "best_epoch": cfg["best_epoch"],
                    "epochs_run": sum(h["phase"] == "train" for h in cfg["history"]),
                    "load_avg_1min": [load0, _load()],
                }
            )
    finally:
        shutil.rmtree(root, ignore_errors=True)
    base = runs[0]
    out_d: dict[str, Any] = {
        "n_scenes": n_scenes,
        "model": model,
        "quick": True,
        "cores": os.cpu_count(),
        "configs": runs,
        "median_s": runs[-1]["wall_s"],
        "min_s": runs[-1]["wall_s"],
        "max_s": runs[-1]["wall_s"],
        "runs": 1,
    }
    for r in runs[1:]:
        out_d[f"wall_speedup_{r['processes']}_vs_1"] = base["wall_s"] / r["wall_s"]
        out_d[f"fit_speedup_{r['processes']}_vs_1"] = base["fit_s"] / r["fit_s"]
        # per epoch: early stopping may end the runs after different epoch counts
        out_d[f"fit_per_epoch_speedup_{r['processes']}_vs_1"] = (base["fit_s"] / base["epochs_run"]) / (
            r["fit_s"] / r["epochs_run"]
        )
    return out_d
