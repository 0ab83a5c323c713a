"""Every model: learns a tiny synthetic problem, exports to ONNX with the same probabilities, is seeded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from spectralgrasp.perception.modeldir import export_onnx
from spectralgrasp.perception.models import MODEL_NAMES, build_model, get_spec
from spectralgrasp.perception.train import PixelPool, TrainConfig, fit

K, C = 12, 3


def _problem(input_kind: str, patch_px: int, n: int = 240, seed: int = 0):
    """Three classes with different mean feature profiles and noise; patches repeat the centre
    pixel's class with a little spatial noise."""
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(C), n // C)
    means = rng.normal(0, 1.0, (C, K))
    x = means[y] + rng.normal(0, 0.5, (y.size, K))
    if input_kind == "patch":
        x = x[:, :, None, None] + rng.normal(0, 0.2, (y.size, K, patch_px, patch_px))
    return PixelPool(x.astype(np.float32), y.astype(np.int64))


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_model_overfits_tiny_problem_and_onnx_matches_torch(name, tmp_path):
    torch.set_num_threads(1)
    spec = get_spec(name)
    pool = _problem(spec.input, spec.patch_px)
    cfg = TrainConfig(
        model=name,
        epochs=15,
        patience=15,
        steps_per_epoch=10,
        batch_size=64,
        lr=5e-3,
        pretrain_epochs=2,
        weight_decay=0.0,
    )
    model = build_model(name, K, C, seed=0)
    res = fit(model, pool, pool, PixelPool(pool.x[:0], pool.y[:0]), cfg, C)
    with torch.inference_mode():
        pred = model(torch.from_numpy(pool.x)).argmax(1).numpy()
    assert np.mean(pred == pool.y) >= 0.97, (name, res.history[-1])
    # ONNX export: same probabilities as torch
    import onnxruntime as ort

    path = tmp_path / "m.onnx"
    export_onnx(spec.for_inference(model, K), path, pool.x.shape[1:])
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    p_onnx = sess.run(None, {"features": pool.x[:50]})[0]
    with torch.inference_mode():
        p_torch = torch.softmax(model(torch.from_numpy(pool.x[:50])), 1).numpy()
    np.testing.assert_allclose(p_onnx, p_torch, atol=1e-5)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_same_seed_same_initial_weights_and_training(name):
    torch.set_num_threads(1)
    spec = get_spec(name)
    pool = _problem(spec.input, spec.patch_px, n=60)
    cfg = TrainConfig(model=name, epochs=2, patience=5, steps_per_epoch=3, batch_size=16, pretrain_epochs=1)
    states = []
    for _ in range(2):
        m = build_model(name, K, C, seed=4)
        fit(m, pool, pool, PixelPool(pool.x[:0], pool.y[:0]), cfg, C)
        states.append(m.state_dict())
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0])


@pytest.mark.parametrize("standardise", [True, False])
@pytest.mark.parametrize(
    "n_features,channels", [(14, (8, 16)), (13, (8, 16)), (30, (8, 16)), (9, (4,)), (12, (3, 5, 6))]
)
def test_ours_inference_forms_equal_the_trained_net(n_features, channels, standardise):
    """OursDense (convolutions as dense matrices, the input standardisation inside the first) and
    OursFolded (max-pool as a max of two GEMMs, BatchNorm folded into the next layer) give the
    trained net's logits, for odd and even lengths, BatchNorm statistics of either sign, with and
    without the input standardisation."""
    from spectralgrasp.perception.models.ours import OursDense, OursFolded, OursNet

    torch.manual_seed(0)
    net = OursNet(n_features, 4, channels=channels, standardise=standardise)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                if m.affine:  # the input standardisation has no learned parameters
                    m.weight.copy_(torch.randn_like(m.weight))  # negative scales too
                    m.bias.copy_(torch.randn_like(m.bias))
                m.running_mean.copy_(torch.randn_like(m.running_mean))
                m.running_var.copy_(torch.rand_like(m.running_var) + 0.1)
    net.eval()
    x = torch.randn(300, n_features) * 3
    with torch.inference_mode():
        want = net(x)
        dense = OursDense(net, n_features).eval()
        np.testing.assert_allclose(dense(x).numpy(), want.numpy(), atol=1e-4, rtol=1e-4)
        np.testing.assert_allclose(OursFolded(dense).eval()(x).numpy(), want.numpy(), atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("standardise", [True, False])
@pytest.mark.parametrize("n_features", [14, 13, 20, 30])
def test_ours_compiled_kernel_equals_the_trained_net(n_features, standardise):
    """The numba forward pass (models/ours_kernel.py), from the state_dict as numpy arrays, gives the
    trained net's probabilities (odd and even lengths, BatchNorm of either sign, with and without the
    input standardisation, more pixels than one tile and a ragged last tile); shapes it does not
    compile are reported, not run."""
    from spectralgrasp.perception.models.ours import OursNet
    from spectralgrasp.perception.models.ours_kernel import TILE, OursKernel

    torch.manual_seed(1)
    net = OursNet(n_features, 4, standardise=standardise)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                if m.affine:
                    m.weight.copy_(torch.randn_like(m.weight))
                    m.bias.copy_(torch.randn_like(m.bias))
                m.running_mean.copy_(torch.randn_like(m.running_mean))
                m.running_var.copy_(torch.rand_like(m.running_var) + 0.1)
    net.eval()
    state = {k: v.numpy() for k, v in net.state_dict().items()}
    assert OursKernel.supports(state, n_features)
    x = torch.randn(2 * TILE + 37, n_features) * 3
    with torch.inference_mode():
        want = torch.softmax(net(x), 1).numpy()
    got = OursKernel.from_state(state, n_features)(x.numpy())
    np.testing.assert_allclose(got, want, atol=2e-5)
    assert not OursKernel.supports(
        {k: v.numpy() for k, v in OursNet(n_features, 4, channels=(4, 8, 8)).state_dict().items()}, n_features
    )
    assert not OursKernel.supports(state, n_features + 4)  # head sized for another input length


def test_ours_loads_a_state_saved_before_the_input_standardisation():
    """A state_dict without `standardise.*` (model dirs saved before it, as the shipped default
    model) loads into a fresh OursNet, which then computes what the net without it computes."""
    from spectralgrasp.perception.models.ours import OursNet

    torch.manual_seed(2)
    old = OursNet(14, 4, standardise=False).eval()
    assert not any(k.startswith("standardise") for k in old.state_dict())
    new = OursNet(14, 4)
    new.load_state_dict(old.state_dict())
    assert new.standardise is None
    x = torch.randn(50, 14) * 3
    with torch.inference_mode():
        np.testing.assert_array_equal(new.eval()(x).numpy(), old(x).numpy())
    with pytest.raises(RuntimeError):  # other missing keys are still refused
        OursNet(14, 4).load_state_dict({k: v for k, v in old.state_dict().items() if k != "head.bias"})
