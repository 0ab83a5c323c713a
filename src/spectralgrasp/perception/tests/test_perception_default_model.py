"""The shipped default textile models load and classify freshly generated, unseen scenes.

Fresh: a new dataset plan (seed 2024, not the seed the models were trained on) draws new physical
samples; a test-split scene of it is simulated and scored on its labelled pixels (fibre labels;
background and invalid pixels not counted). The bounds are floors below what the model cards report
on their own test splits (full 0.93 over its dataset's seven test scenes, quick 0.80 over two): one
scene holds few pieces per class, so its OA spreads widely.
The full model's object-level discriminant is also scored there, on the scene's pieces.
"""

from __future__ import annotations

import numpy as np
import pytest

from spectralgrasp.perception.classify import load_classifier
from spectralgrasp.perception.modeldir import DEFAULT_MODEL_DIR, DEFAULT_QUICK_MODEL_DIR, ModelDir

QUICK_BOUND = 0.70
FULL_BOUND = 0.80
OBJECT_BOUND = 0.85  # pieces of the fresh scene labelled right by the object model (its card: 0.999)


def _fresh_scene_oa(quick: bool, objects: list | None = None) -> float:
    from spectralgrasp.datasets.make import generate_scene, plan_dataset
    from spectralgrasp.world import materials

    plan = plan_dataset(n_scenes=3, seed=2024)
    rec, _ = generate_scene(plan, plan.scene_splits.index("test"), quick=quick, rgb=False)
    cube = rec.cube
    clf = load_classifier(n_bands=cube.reflectance.shape[2], threads=1)
    probs = clf.predict_proba(cube)
    cls = rec.ground_truth.class_id
    fibre = np.array(
        [clf.labels.index(n.split("/")[0]) if n.split("/")[0] in clf.labels else -1 for n in materials.CLASS_NAMES]
    )
    lab = cube.valid & (cls >= 0)
    truth = fibre[cls[lab]]
    pred = probs.label_image()[lab]
    assert (truth >= 0).all()
    if objects is not None and probs.object_model is not None:
        from spectralgrasp.datasets.interiors import piece_means

        targets = np.where(lab, fibre[np.clip(cls, 0, None)], -1).astype(np.int16)
        x, y = piece_means(probs.object_input(), rec.ground_truth.instance_id, targets)
        objects.extend((probs.object_model.predict_proba(x).argmax(1) == y).tolist())
    return float(np.mean(pred == truth))


def test_default_models_load_and_are_small():
    for d, bands in ((DEFAULT_MODEL_DIR, 448), (DEFAULT_QUICK_MODEL_DIR, 24)):
        md = ModelDir.load(d)
        assert md.labels == ("linen", "wool", "silk", "acetate") and md.config["n_bands"] == bands
        assert sum(f.stat().st_size for f in d.iterdir()) < 1_000_000
    assert load_classifier().model_dir.path == DEFAULT_MODEL_DIR
    # the full model labels pieces from their log mean reflectance (perception/object_model.py,
    # `train-objects`); its config and card hold the validation figures of that object model
    full = ModelDir.load(DEFAULT_MODEL_DIR)
    assert full.object_model is not None and full.object_model.labels == full.labels
    assert full.object_model.input == "log_reflectance" and full.object_model.n_features == full.mnf.n_bands
    v = full.config["object_model"]["figures"]["validation"]
    assert v["pieces"] >= 500 and set(v["per_dye"]) == {"black", "white", "blue", "yellow"}
    assert "## Object model (train-objects)" in (DEFAULT_MODEL_DIR / "README.md").read_text()


def test_default_models_weights_npz_is_weights_pt_and_runs_compiled():
    """weights.npz (what the default numba runtime reads) holds exactly weights.pt's tensors, and
    "auto" picks the compiled kernel for the shipped models."""
    import torch

    for d in (DEFAULT_MODEL_DIR, DEFAULT_QUICK_MODEL_DIR):
        pt = torch.load(d / "weights.pt", map_location="cpu", weights_only=True)
        npz = ModelDir.load(d).numpy_state()
        assert set(npz) == set(pt)
        assert all(np.array_equal(npz[k], pt[k].numpy()) for k in pt)
        assert load_classifier(d).runtime == "numba"


def test_default_quick_model_scores_on_a_fresh_scene():
    assert _fresh_scene_oa(quick=True) > QUICK_BOUND


@pytest.mark.slow
def test_default_full_model_scores_on_a_fresh_full_size_scene():
    objects: list[bool] = []
    assert _fresh_scene_oa(quick=False, objects=objects) > FULL_BOUND
    assert len(objects) >= 10 and np.mean(objects) >= OBJECT_BOUND, objects
