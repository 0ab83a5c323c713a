"""`dataset make --ray`: the scenes of a dataset as Ray tasks, the same bytes as the in-process run.

How the work is cut, and why:
  * The driver draws the plan (`datasets.make.plan_dataset`: the sample pool, the split of every
    sample and every scene's seed and layout). It is small and fixes everything random, so a scene
    depends only on (plan, index) and can be made anywhere.
  * One scene per task. A task builds its scene, scans it with the simulated PRISM, reconstructs
    the cube and writes the scene folder itself (cube.h5, labels.h5, rgb.png, scene.json), first
    into a private staging folder and then renamed into the dataset's build folder, so a task that
    dies half-way leaves no half-written scene, and a retry starts clean. Only the scene's
    manifest entry (a few hundred bytes) travels back to the driver; the cubes never pass through
    the object store.
  * A session records dark and white references once, with the first scan, and reuses them
    (`datasets.make.iter_scenes`). To give the same bytes, scene 0 runs first and its references
    are put in the object store for the other tasks: the run costs one scene of serial time
    before the fan-out.
  * Tasks that die with their worker (killed, out of memory, a lost node) are retried by Ray
    (`max_retries`), and so are OSErrors (a shared filesystem hiccup); any other exception is
    deterministic for a given plan, so it is reported at once. On any failure the build folder is
    removed and the error names the scene: the output folder is the previous dataset or nothing,
    never half of one (`datasets.make.publish_dataset` writes the manifest last and renames).
  * Results must be written where the driver can read them: the output folder has to be on a
    filesystem every node mounts at the same path. The driver checks every file the tasks
    reported before it writes the manifest, and says so when one is missing.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from spectralgrasp.datasets import make as dmake
from spectralgrasp.errors import ClusterError
from spectralgrasp.world.scenes import SceneConfig

SHARED_FS_FIX = (
    "put --out on a filesystem every Ray node mounts at the same path (NFS, Lustre, ...); see docs/cluster.md"
)

# progress(done, total, scene_id)
Progress = Callable[[int, int, str], None]


def _limit_threads() -> None:
    """Use only the CPUs Ray gave this task: numba's parallel kernels would otherwise start one
    thread per core in every worker and oversubscribe the node."""
    import numba
    import ray

    if not ray.is_initialized():  # called in-process (tests): leave numba as it is
        return
    n = int(ray.get_runtime_context().get_assigned_resources().get("CPU", 1) or 1)
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))


def _scene_task(
    plan: dmake.DatasetPlan,
    index: int,
    build_dir: str,
    quick: bool,
    rgb: bool,
    config: SceneConfig,
    compression: str | None,
    dataset_seed: int,
    references: Any,
    generate: Callable[..., Any] | None,
) -> tuple[dict[str, Any], Any, dict[str, Any]]:
    """Make scene `index` and write its folder into `build_dir` -> (manifest entry, the references
    its scan recorded (None when they were given), {node, pid, wall_s, cpu_s, started_at, ended_at} of this task)."""
    t0, c0, started = time.perf_counter(), time.process_time(), time.time()
    _limit_threads()
    gen = generate or dmake.generate_scene
    rec, used = gen(plan, index, quick=quick, rgb=rgb, config=config, references=references)
    build = Path(build_dir)
    final = build / rec.scene_id
    staging = Path(tempfile.mkdtemp(prefix=f".{rec.scene_id}.", suffix=".partial", dir=build))
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(staging, 0o777 & ~mask)  # as a plain mkdir would make it
    try:
        entry = dmake.write_scene(staging, rec, plan.sample_split, dataset_seed, compression)
        if final.exists():  # an earlier attempt that died after its rename
            shutil.rmtree(final)
        os.replace(staging, final)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    info = {
        "node": os.uname().nodename,
        "pid": os.getpid(),
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "started_at": started,
        "ended_at": time.time(),
    }
    return entry, (used if references is None else None), info


def _failure(plan: dmake.DatasetPlan, index: int, err: BaseException) -> ClusterError:
    cause = getattr(err, "cause", None) or err
    return ClusterError(
        f"dataset make --ray: scene_{index:04d} (seed {plan.scene_seeds[index]})",
        f"the task failed after its retries: {type(cause).__name__}: {str(cause).strip()[:2000]}",
        "nothing was written; rerun, or run `spectralgrasp dataset make` without --ray to see the error in-process",
    )


def make_dataset_ray(
    out: Path,
    n_scenes: int,
    seed: int,
    layout: str = "mixed",
    difficulty: str = "realistic",
    quick: bool = False,
    *,
    address: str = "auto",
    fibres: Sequence[str] | None = None,
    dyes: Sequence[str] | None = None,
    samples_per_class: Sequence[int] = dmake.SAMPLES_PER_CLASS,
    rgb: bool = True,
    compression: str | None = None,
    config: SceneConfig | None = None,
    max_retries: int = 2,
    progress: Progress | None = None,
    generate: Callable[..., Any] | None = None,
    task_info: dict[int, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """`datasets.make.make_dataset` with one Ray task per scene on the cluster at `address`;
    returns the manifest (equal to the in-process one). `generate` replaces
    `datasets.make.generate_scene` in the tasks (same signature; for tests and custom imagers).
    `task_info`, if given, receives {scene index: the task's info (`_scene_task`)} (benchmarks)."""
    from spectralgrasp.cluster.ray_runtime import ray_session

    config = config or SceneConfig()
    plan = dmake.plan_dataset(n_scenes, seed, layout, difficulty, fibres, dyes, samples_per_class, config=config)
    out = Path(out)
    with ray_session(address) as ray:
        tmp, previous = dmake._fresh_folder(out)
        try:
            task = ray.remote(_scene_task).options(num_cpus=1, max_retries=int(max_retries), retry_exceptions=[OSError])
            plan_ref = ray.put(plan)
            args = (str(tmp), quick, rgb, config, compression, seed)
            entries: dict[int, dict[str, Any]] = {}
            infos: dict[int, dict[str, Any]] = task_info if task_info is not None else {}

            def done(index: int, entry: dict[str, Any], info: dict[str, Any]) -> None:
                entries[index], infos[index] = entry, info
                if progress is not None:
                    progress(len(entries), n_scenes, entry["id"])

            # Scene 0 first: its scan records the session's dark and white references.
            try:
                entry, references, info = ray.get(task.remote(plan_ref, 0, *args, None, generate))
            except Exception as e:
                raise _failure(plan, 0, e) from e
            done(0, entry, info)
            pending = {}
            if n_scenes > 1:
                refs_ref = ray.put(references)
                pending = {task.remote(plan_ref, i, *args, refs_ref, generate): i for i in range(1, n_scenes)}
            try:
                while pending:
                    ready, _ = ray.wait(list(pending), num_returns=1)
                    index = pending.pop(ready[0])
                    try:
                        entry, _, info = ray.get(ready[0])
                    except Exception as e:
                        raise _failure(plan, index, e) from e
                    done(index, entry, info)
            finally:
                for ref in pending:  # a failure: stop the rest, the dataset will not be written
                    ray.cancel(ref, force=True)
            scenes = [entries[i] for i in range(n_scenes)]
            _check_visible(tmp, scenes, {i: v["node"] for i, v in infos.items()})
            for leftover in tmp.glob(".scene_*.partial"):  # staging folders of workers that died
                shutil.rmtree(leftover, ignore_errors=True)
            manifest = dmake.dataset_manifest(
                plan,
                scenes,
                seed=seed,
                layout=layout,
                difficulty=difficulty,
                quick=quick,
                samples_per_class=samples_per_class,
                rgb=rgb,
                compression=compression,
                config=config,
            )
            dmake.publish_dataset(tmp, out, previous, plan, manifest)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return manifest


def _check_visible(tmp: Path, scenes: list[dict[str, Any]], nodes: dict[int, str]) -> None:
    here = os.uname().nodename
    for i, s in enumerate(scenes):
        missing = [f for f in s["files"].values() if not (tmp / f).is_file()]
        if missing:
            raise ClusterError(
                f"dataset make --ray: {s['id']}",
                f"written on node {nodes.get(i, '?')!r} but {missing} is not visible on the driver "
                f"({here!r}) under {tmp}",
                SHARED_FS_FIX,
            )


__all__ = ["make_dataset_ray"]
