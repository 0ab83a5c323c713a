"""`spectralgrasp train` unchanged under `torchrun --nproc_per_node 2` (2 gloo processes on this
machine) against the same command in one process: the model trains, only rank 0 writes, and the
test accuracy matches the one-process run within OA_TOLERANCE.

Why a tolerance and not equality: with N processes each rank takes 1/N of the same global batch
and DDP averages the gradients, so the optimiser steps are those of the one-process run except
for BatchNorm, whose batch statistics are per rank (B/N pixels). The tolerance is 0.03 absolute
OA: about 1.6x the half-width of the one-process run's 95 % interval on this test split
(~900 pixels, ±0.018), i.e. "the same model up to the test split's own sampling noise".
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from spectralgrasp.cluster.tests._torchrun import clean_env, run_torchrun

pytestmark = pytest.mark.slow

OA_TOLERANCE = 0.03
SPECTRALGRASP = str(Path(sys.executable).with_name("spectralgrasp"))


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    sys.path.insert(0, str(Path(__file__).parents[2] / "perception" / "tests"))
    from conftest import fake_image  # the perception tests' stand-in imager: 16 bands, 72 x 48 px

    from spectralgrasp.datasets import make

    out = tmp_path_factory.mktemp("ddp") / "ds"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(make, "image_scene", fake_image)
        make.make_dataset(out, n_scenes=5, seed=3, layout="discrete", rgb=False)
    return out


def _train(torchrun: bool, out: Path) -> dict:
    args = [SPECTRALGRASP, "train", "--data", str(out.parent.parent / "ds"), "-o", str(out), "--quick"]
    r = (
        run_torchrun(args, [out], timeout=600)
        if torchrun
        else subprocess.run(args, env=clean_env(), capture_output=True, text=True, timeout=600)
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    return {"stdout": r.stdout, "config": json.loads((out / "config.json").read_text())}


def test_train_under_torchrun_matches_one_process(tiny_dataset, tmp_path):
    (tmp_path / "ds").symlink_to(tiny_dataset)
    one = _train(False, tmp_path / "models" / "one")
    two = _train(True, tmp_path / "models" / "two")
    assert "on 2 processes" in two["stdout"] and two["stdout"].count("wrote ") == 1  # rank 0 alone reports
    assert sorted(p.name for p in (tmp_path / "models").iterdir()) == ["one", "two"]  # nothing else written
    assert two["config"]["command"].startswith("torchrun (world size 2, gloo) spectralgrasp train")
    oa1, oa2 = one["config"]["test"]["oa"], two["config"]["test"]["oa"]
    n_classes = len(json.loads((tmp_path / "models" / "two" / "labels.json").read_text()))
    assert oa2 > 3.0 / n_classes  # it trained: far above chance
    assert abs(oa2 - oa1) <= OA_TOLERANCE, (oa1, oa2)
