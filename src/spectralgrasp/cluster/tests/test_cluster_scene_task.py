"""The pieces of `dataset make --ray` that need no cluster: the task body run in-process (with the
fake imager of the dataset tests), the address check and the shared-filesystem check."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parents[2] / "datasets" / "tests"))
from _dataset_fakes import fake_imager  # noqa: E402,F401  (fixture)

from spectralgrasp.cluster import datasets as cds  # noqa: E402
from spectralgrasp.cluster.ray_runtime import _check_address  # noqa: E402
from spectralgrasp.datasets import make as dmake  # noqa: E402
from spectralgrasp.errors import ClusterError  # noqa: E402
from spectralgrasp.world.scenes import SceneConfig  # noqa: E402


def _task(plan, index, build, generate=None, references=None):
    return cds._scene_task(plan, index, str(build), False, True, SceneConfig(), None, 11, references, generate)


def test_task_writes_the_scene_the_in_process_builder_writes(tmp_path, fake_imager):
    plan = dmake.plan_dataset(2, seed=11, layout="discrete")
    build = tmp_path / "build"
    build.mkdir()
    entry, refs, info = _task(plan, 1, build)
    assert (
        refs == "refs" and info["node"] and info["cpu_s"] > 0
    )  # no references given: the task hands back the ones it recorded
    rec, _ = dmake.generate_scene(plan, 1, rgb=True)
    expected = dmake.write_scene(tmp_path / "direct" / rec.scene_id, rec, plan.sample_split, 11)
    assert entry == expected
    for name in ("cube.h5", "labels.h5", "rgb.png", "scene.json"):
        assert (build / "scene_0001" / name).read_bytes() == (tmp_path / "direct" / "scene_0001" / name).read_bytes()
    assert sorted(p.name for p in build.iterdir()) == ["scene_0001"]  # no staging folder left
    # given references are not sent back (they would travel through the object store per task)
    assert _task(plan, 1, build, references="refs")[1] is None


def test_task_failure_leaves_no_scene_and_a_retry_replaces_a_stale_one(tmp_path, fake_imager, monkeypatch):
    plan = dmake.plan_dataset(2, seed=11, layout="discrete")
    build = tmp_path / "build"
    (build / "scene_0000").mkdir(parents=True)
    (build / "scene_0000" / "cube.h5").write_bytes(b"half of an earlier attempt")

    def broken_labels(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(dmake, "write_labels", broken_labels)
    with pytest.raises(OSError, match="disk full"):
        _task(plan, 0, build)
    assert sorted(p.name for p in build.iterdir()) == ["scene_0000"]  # staging removed, nothing renamed
    monkeypatch.undo()
    from _dataset_fakes import fake_image

    monkeypatch.setattr(dmake, "image_scene", fake_image)
    _task(plan, 0, build)
    assert (build / "scene_0000" / "cube.h5").read_bytes() != b"half of an earlier attempt"
    assert sorted(p.name for p in (build / "scene_0000").iterdir()) == ["cube.h5", "labels.h5", "rgb.png", "scene.json"]


def test_a_scene_the_driver_cannot_see_names_the_node_and_the_fix(tmp_path):
    scenes = [{"id": "scene_0000", "files": {"cube": "scene_0000/cube.h5"}}]
    with pytest.raises(ClusterError, match=r"scene_0000.*'node-b'.*filesystem every Ray node mounts"):
        cds._check_visible(tmp_path, scenes, {0: "node-b"})
    (tmp_path / "scene_0000").mkdir()
    (tmp_path / "scene_0000" / "cube.h5").write_bytes(b"x")
    cds._check_visible(tmp_path, scenes, {0: "node-b"})


@pytest.mark.parametrize("address", ["auto", "10.0.0.1:6379", "head.local:6380", "ray://h:10001"])
def test_addresses_accepted(address):
    assert _check_address(address) == address


@pytest.mark.parametrize("address", ["", "head", "head:port", ":6379"])
def test_bad_address_names_the_expected_form(address):
    with pytest.raises(ClusterError, match="expected 'auto' or HOST:PORT"):
        _check_address(address)


def test_cli_rejects_a_bad_ray_address_before_writing(tmp_path):
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app

    r = CliRunner().invoke(app, ["dataset", "make", "--out", str(tmp_path / "ds"), "--quick", "--ray", "headnode"])
    assert r.exit_code == 2 and "expected 'auto' or HOST:PORT" in r.output
    assert not (tmp_path / "ds").exists()
