"""`classify-batch`: per-pixel classification of every cube in a folder, in-process or as Ray tasks.

One cube per unit of work (`classify_file`): read the cube, classify its valid pixels with the
model dir (perception/classify.py, ONNX Runtime or torch), write the probabilities file
(perception/labelsfile.py format) atomically, and return one summary row. In-process the files
are done one after the other; with `address` each is a Ray task (one CPU, the runtime limited to
the CPUs Ray assigned), so a worker that classifies several cubes loads the model once
(`_CLASSIFIERS`, per worker process). The cube and the probabilities never pass through Ray's
object store: the task reads and writes them on the filesystem, which must be shared between the
nodes (docs/cluster.md).

Output layout: OUT/<cube's path relative to FOLDER, '.h5' -> '.classes.h5'>, and OUT/summary.json
(one row per cube, written last). The same cube, model, runtime and thread count give the same
bytes in-process and on Ray (tests/test_cluster_ray_classify.py).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable

from spectralgrasp.errors import ClusterError, FieldError

SUFFIX = ".classes.h5"
_CLASSIFIERS: dict[tuple[str, str, int], Any] = {}

# progress(done, total, cube path relative to the folder)
Progress = Callable[[int, int, str], None]


def find_cubes(folder: str | os.PathLike) -> list[Path]:
    """Every corrected-cube file under `folder` (HDF5 whose `format` attribute is the cube
    format), sorted; raw scans, labels and probabilities files beside them are skipped."""
    import h5py

    from spectralgrasp.cube.cubefile import FORMAT_NAME

    root = Path(folder)
    if not root.is_dir():
        raise FieldError(str(root), "(path)", "is not a folder", "give a folder of cubes, e.g. a dataset folder")
    found = []
    for p in sorted(root.rglob("*.h5")):
        if p.name.startswith(".") or p.name.endswith(SUFFIX):
            continue
        try:
            with h5py.File(p, "r") as h5:
                if h5.attrs.get("format") == FORMAT_NAME:
                    found.append(p)
        except OSError:
            continue
    if not found:
        raise FieldError(
            str(root), "(cubes)", "holds no corrected cube (*.h5 written by `reconstruct` or `dataset make`)"
        )
    return found


def output_path(cube: Path, folder: Path, out: Path) -> Path:
    rel = cube.relative_to(folder)
    return out / rel.parent / (rel.name[:-3] + SUFFIX)


def _classifier(model: str | None, runtime: str, threads: int, n_bands: int) -> Any:
    from spectralgrasp.perception.classify import load_classifier

    key = (str(model) if model else f"default:{n_bands}", runtime, threads)
    if key not in _CLASSIFIERS:
        _CLASSIFIERS[key] = load_classifier(model, runtime=runtime, threads=threads, n_bands=None if model else n_bands)
    return _CLASSIFIERS[key]


def classify_file(
    cube_path: str, out_path: str, model: str | None, runtime: str, threads: int, rel: str
) -> dict[str, Any]:
    """Classify one cube and write its probabilities file -> its summary row."""
    import numpy as np

    from spectralgrasp.cube.cubefile import read_cube
    from spectralgrasp.perception.labelsfile import write_probabilities

    t0 = time.perf_counter()
    cube = read_cube(cube_path)
    clf = _classifier(model, runtime, threads, cube.reflectance.shape[2])
    t1 = time.perf_counter()
    probs = clf.predict_proba(cube)
    t2 = time.perf_counter()
    write_probabilities(out_path, probs, cube, {"model": str(clf.model_dir.path), "runtime": clf.runtime, "cube": rel})
    n = int(probs.mask.sum())
    counts = np.bincount(probs.label_image()[probs.mask].astype(np.int64), minlength=len(probs.labels))
    return {
        "cube": rel,
        "out": str(out_path),
        "pixels": n,
        "shape": list(cube.shape),
        "class_fraction": {lab: float(c / max(n, 1)) for lab, c in zip(probs.labels, counts)},
        "read_s": t1 - t0,
        "classify_s": t2 - t1,
        "total_s": time.perf_counter() - t0,
        "node": os.uname().nodename,
    }


def _ray_file(*args: Any) -> dict[str, Any]:
    import ray

    n = int(ray.get_runtime_context().get_assigned_resources().get("CPU", 1) or 1)
    return classify_file(*args[:4], max(1, n), *args[5:])


def classify_batch(
    folder: str | os.PathLike,
    out: str | os.PathLike,
    model: str | None = None,
    *,
    runtime: str = "auto",
    threads: int = 1,
    address: str | None = None,
    progress: Progress | None = None,
    max_retries: int = 2,
) -> dict[str, Any]:
    """Classify every cube under `folder` into `out` (layout: module docstring) -> the summary.
    `address` None: in-process with `threads`; else Ray tasks of one CPU each."""
    from spectralgrasp.util_io import write_json

    folder, out = Path(folder), Path(out)
    cubes = find_cubes(folder)
    jobs = [
        (
            str(c),
            str(output_path(c, folder, out)),
            str(model) if model else None,
            runtime,
            threads,
            str(c.relative_to(folder)),
        )
        for c in cubes
    ]
    rows: dict[str, dict[str, Any]] = {}
    t0 = time.perf_counter()

    def done(row: dict[str, Any]) -> None:
        rows[row["cube"]] = row
        if progress is not None:
            progress(len(rows), len(jobs), row["cube"])

    if address is None:
        for job in jobs:
            done(classify_file(*job))
        mode = f"in-process, {threads} thread(s)"
    else:
        from spectralgrasp.cluster.ray_runtime import ray_session

        with ray_session(address) as ray:
            task = ray.remote(_ray_file).options(num_cpus=1, max_retries=int(max_retries), retry_exceptions=[OSError])
            pending = {task.remote(*job): job for job in jobs}
            try:
                while pending:
                    ready, _ = ray.wait(list(pending), num_returns=1)
                    job = pending.pop(ready[0])
                    try:
                        done(ray.get(ready[0]))
                    except Exception as e:
                        cause = getattr(e, "cause", None) or e
                        raise ClusterError(
                            f"classify-batch --ray: {job[5]}",
                            f"the task failed after its retries: {type(cause).__name__}: {cause}",
                            "rerun without --ray to see the error in-process",
                        ) from e
            finally:
                for ref in pending:
                    ray.cancel(ref, force=True)
        mode = f"ray {address}, 1 thread per task"
        missing = [r["out"] for r in rows.values() if not Path(r["out"]).is_file()]
        if missing:
            raise ClusterError(
                "classify-batch --ray",
                f"{len(missing)} results are not visible here, e.g. {missing[0]}",
                "put -o on a filesystem every Ray node mounts at the same path; see docs/cluster.md",
            )
    ordered = [rows[j[5]] for j in jobs]
    summary = {
        "folder": str(folder),
        "model": str(model) if model else "default",
        "runtime": runtime,
        "mode": mode,
        "n_cubes": len(ordered),
        "pixels": sum(r["pixels"] for r in ordered),
        "wall_s": time.perf_counter() - t0,
        "cubes": ordered,
    }
    write_json(out / "summary.json", summary)
    return summary


__all__ = ["classify_batch", "classify_file", "find_cubes", "output_path", "SUFFIX"]
