"""`dataset make --ray` and `classify-batch --ray` on a real local Ray cluster (`ray start --head` on
loopback, 2 worker slots, stopped at the end): the same bytes as the in-process run, a failed scene
reported with nothing written, a crashed worker retried. Quick-camera scenes; ~3 min on 2 shared
cores, hence slow."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from spectralgrasp.cluster.datasets import make_dataset_ray
from spectralgrasp.cluster.ray_runtime import LocalRayHead, import_ray
from spectralgrasp.datasets.make import make_dataset, read_manifest
from spectralgrasp.errors import ClusterError

pytestmark = pytest.mark.slow

N_SCENES, SEED = 3, 5


@pytest.fixture(scope="module")
def ray_cluster():
    with LocalRayHead(num_cpus=2, object_store_bytes=200_000_000) as head:
        ray = import_ray()
        ray.init(address=head.address, logging_level="WARNING", log_to_driver=False)
        try:
            yield head.address
        finally:
            ray.shutdown()


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    out = tmp_path_factory.mktemp("single") / "ds"
    return out, make_dataset(out, n_scenes=N_SCENES, seed=SEED, quick=True)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _assert_same_dataset(a: Path, b: Path) -> None:
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    differ = [k for k in fa if fa[k] != fb[k]]
    assert not differ, f"files differ from the in-process run: {differ}"


def test_cli_ray_dataset_is_byte_identical_to_in_process(ray_cluster, in_process, tmp_path):
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app

    single, manifest = in_process
    out = tmp_path / "ds"
    r = CliRunner().invoke(
        app,
        [
            "dataset",
            "make",
            "--out",
            str(out),
            "--scenes",
            str(N_SCENES),
            "--seed",
            str(SEED),
            "--quick",
            "--ray",
            ray_cluster,
        ],
    )
    assert r.exit_code == 0, r.output
    assert f"wrote {out}: {N_SCENES} scenes on Ray" in r.output
    assert read_manifest(out) == manifest
    _assert_same_dataset(single, out)
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no build or staging folder left


def test_failed_scene_is_reported_and_nothing_is_written(ray_cluster, in_process, tmp_path):
    single, manifest = in_process
    out = tmp_path / "ds"
    shutil.copytree(single, out)  # an earlier dataset in the output folder

    def fails_on_scene_1(plan, index, **kw):
        if index == 1:
            raise ValueError("simulated bad scene")
        from spectralgrasp.datasets.make import generate_scene

        return generate_scene(plan, index, **kw)

    with pytest.raises(ClusterError, match=r"scene_0001 .*ValueError: simulated bad scene"):
        make_dataset_ray(out, N_SCENES, SEED + 1, quick=True, address=ray_cluster, generate=fails_on_scene_1)
    assert read_manifest(out) == manifest  # the previous dataset, untouched
    _assert_same_dataset(single, out)
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]


def test_crashed_worker_is_retried(ray_cluster, in_process, tmp_path):
    single, manifest = in_process
    marker = tmp_path / "crashed-once"

    def crashes_once_on_scene_2(plan, index, **kw):
        import os

        from spectralgrasp.datasets.make import generate_scene

        if index == 2 and not marker.exists():
            marker.touch()
            os._exit(1)  # the worker process dies, as on a kill or out-of-memory
        return generate_scene(plan, index, **kw)

    out = tmp_path / "ds"
    seen = []
    m = make_dataset_ray(
        out,
        N_SCENES,
        SEED,
        quick=True,
        address=ray_cluster,
        generate=crashes_once_on_scene_2,
        progress=lambda done, total, sid: seen.append((done, total, sid)),
    )
    assert marker.exists() and m == manifest
    _assert_same_dataset(single, out)
    assert [d for d, _, _ in seen] == [1, 2, 3] and {t for _, t, _ in seen} == {3}
    assert [s for _, _, s in seen] == ["scene_0000", "scene_0001", "scene_0002"]  # references first; 2 retried last
    assert not list(out.glob(".scene_*"))  # the dead worker's staging folder is gone


def test_classify_batch_on_ray_is_identical_to_in_process(ray_cluster, in_process, tmp_path):
    """The in-process dataset's quick cubes, the shipped quick-sensor model, the default runtime with one
    thread in both runs (a Ray task gets one CPU): the same probabilities files, byte for byte."""
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app
    from spectralgrasp.cluster.perception import classify_batch

    single, manifest = in_process
    local = classify_batch(single, tmp_path / "local", threads=1)
    r = CliRunner().invoke(app, ["classify-batch", str(single), "-o", str(tmp_path / "ray"), "--ray", ray_cluster])
    assert r.exit_code == 0, r.output
    assert f"classify-batch: {N_SCENES} cubes, ray" in r.output and "wrote 3 probabilities files" in r.output
    on_ray = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert (
        [c["cube"] for c in on_ray["cubes"]]
        == [c["cube"] for c in local["cubes"]]
        == [s["files"]["cube"] for s in manifest["scenes"]]
    )
    for row in local["cubes"]:
        rel = Path(row["cube"]).with_name("cube.classes.h5")
        assert (tmp_path / "ray" / rel).read_bytes() == (tmp_path / "local" / rel).read_bytes(), rel
    assert all(c["pixels"] > 0 for c in on_ray["cubes"])
