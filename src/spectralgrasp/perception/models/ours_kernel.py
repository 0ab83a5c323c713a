"""Ours at inference as one compiled loop (numba): the `numba` runtime of `perception/classify.py`.

The network of `models/ours.py` (Conv1d -> MaxPool1d(2) -> ReLU -> BatchNorm, twice, then Linear
and a softmax) written out as convolutions, for a tile of 256 pixels at a time with the pixel as
the innermost loop, so every weight is a scalar broadcast over a SIMD register of pixels and every
intermediate stays in the core's cache. Why not the ONNX graph: there each Conv1d is a dense
matrix on the fixed-length input (`OursFolded`), which on 20 features does 2.5x the arithmetic of
the convolution (a kernel of 3 touches 3 of 20 inputs), plus separate passes for the max and the
clip; written as convolutions the network runs about twice as fast on this CPU
(`spectralgrasp bench --only classifier_throughput`).

The input standardisation (`OursNet.standardise`, a per-feature affine map in eval mode) is
applied as the input tile is filled; a state from before it (no `standardise.*`) gets the identity.

Same arithmetic as `OursNet.eval()` (float32; the sums run in another order, so the probabilities
agree to ~1e-6: `tests/test_perception_models.py`). Only the shape `OursNet` has by default is
compiled: two blocks of kernel 3 (padding 1); `OursKernel.supports` says whether a state fits.
The weights come from the model dir's `weights.npz` (the state_dict as numpy arrays), so this
runtime needs neither torch nor ONNX Runtime for the network.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

TILE = 256  # pixels per inner tile: the activations of one tile are ~100 kB


@njit(nogil=True, cache=True, fastmath=False)
def _forward(f, s0, t0, w1, b1, s1, t1, w2, b2, s2, t2, wh, bh, out):  # pragma: no cover - compiled
    n, k = f.shape
    c1n, c2n, ncls = w1.shape[0], w2.shape[0], bh.size
    l1 = k // 2  # MaxPool1d(2) drops an odd last sample
    l2 = l1 // 2
    fp = np.zeros((k + 2, TILE), np.float32)  # input, zero-padded by one sample each side
    h1 = np.zeros((c1n, l1 + 2, TILE), np.float32)  # block 1 output, zero-padded for block 2's conv
    h2 = np.empty((c2n, l2, TILE), np.float32)
    ye = np.empty(TILE, np.float32)
    yo = np.empty(TILE, np.float32)
    lg = np.empty((ncls, TILE), np.float32)
    zero = np.float32(0.0)
    for start in range(0, n, TILE):
        m = min(TILE, n - start)
        for p in range(m):
            for i in range(k):
                fp[i + 1, p] = s0[i] * f[start + p, i] + t0[i]
        # block 1: conv at positions 2j and 2j + 1, max, ReLU, BatchNorm (affine)
        for c in range(c1n):
            a0, a1, a2, bias = w1[c, 0], w1[c, 1], w1[c, 2], b1[c]
            for j in range(l1):
                q = 2 * j
                for p in range(m):
                    e = bias + a0 * fp[q, p] + a1 * fp[q + 1, p] + a2 * fp[q + 2, p]
                    o = bias + a0 * fp[q + 1, p] + a1 * fp[q + 2, p] + a2 * fp[q + 3, p]
                    h1[c, j + 1, p] = s1[c] * max(max(e, o), zero) + t1[c]
        # block 2: the same over c1n input channels
        for oc in range(c2n):
            for j in range(l2):
                q = 2 * j
                for p in range(m):
                    ye[p] = b2[oc]
                    yo[p] = b2[oc]
                for ci in range(c1n):
                    a0, a1, a2 = w2[oc, ci, 0], w2[oc, ci, 1], w2[oc, ci, 2]
                    for p in range(m):
                        x1, x2 = h1[ci, q + 1, p], h1[ci, q + 2, p]
                        ye[p] += a0 * h1[ci, q, p] + a1 * x1 + a2 * x2
                        yo[p] += a0 * x1 + a1 * x2 + a2 * h1[ci, q + 3, p]
                for p in range(m):
                    h2[oc, j, p] = s2[oc] * max(max(ye[p], yo[p]), zero) + t2[oc]
        # head (flattened channel-major, as torch's flatten) and softmax
        for kk in range(ncls):
            for p in range(m):
                lg[kk, p] = bh[kk]
            for oc in range(c2n):
                for j in range(l2):
                    wv = wh[kk, oc * l2 + j]
                    for p in range(m):
                        lg[kk, p] += wv * h2[oc, j, p]
        for p in range(m):
            mx = lg[0, p]
            for kk in range(1, ncls):
                mx = max(mx, lg[kk, p])
            tot = zero
            for kk in range(ncls):
                tot += np.exp(lg[kk, p] - mx)
            for kk in range(ncls):
                out[start + p, kk] = np.exp(lg[kk, p] - mx) / tot


def _affine(state: dict[str, np.ndarray], prefix: str, eps: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """BatchNorm1d in eval mode as scale * x + shift (torch's default eps; weight 1, bias 0 without
    learned parameters, as the input standardisation)."""
    var = state[f"{prefix}.running_var"]
    weight, bias = state.get(f"{prefix}.weight", np.ones_like(var)), state.get(f"{prefix}.bias", np.zeros_like(var))
    scale = weight / np.sqrt(var + eps)
    return scale.astype(np.float32), (bias - state[f"{prefix}.running_mean"] * scale).astype(np.float32)


@dataclass(frozen=True)
class OursKernel:
    """The trained OursNet's weights, ready for the compiled forward pass."""

    n_features: int
    arrays: tuple[np.ndarray, ...]  # s0, t0, w1, b1, s1, t1, w2, b2, s2, t2, w_head, b_head (float32, contiguous)

    # OursNet's state_dict keys: features.{0,4} the convolutions, features.{3,7} the BatchNorms
    KEYS = (
        "features.0.weight",
        "features.0.bias",
        "features.3.running_var",
        "features.4.weight",
        "features.4.bias",
        "features.7.running_var",
        "head.weight",
        "head.bias",
    )

    @classmethod
    def supports(cls, state: dict[str, np.ndarray], n_features: int) -> bool:
        """True when `state` is a two-block OursNet with kernel 3 on `n_features` inputs."""
        if not all(k in state for k in cls.KEYS) or any(k.startswith("features.8") for k in state):
            return False
        w1, w2, wh = state["features.0.weight"], state["features.4.weight"], state["head.weight"]
        std = state.get("standardise.running_mean")
        return (
            (std is None or std.shape == (n_features,))
            and w1.ndim == 3
            and w1.shape[1:] == (1, 3)
            and w2.ndim == 3
            and w2.shape[1:] == (w1.shape[0], 3)
            and wh.shape[1] == w2.shape[0] * ((n_features // 2) // 2)
        )

    @classmethod
    def from_state(cls, state: dict[str, np.ndarray], n_features: int) -> "OursKernel":
        s = {k: np.asarray(v, np.float64) for k, v in state.items()}
        if "standardise.running_mean" in s:
            s0, t0 = _affine(s, "standardise")
        else:  # saved before the input standardisation
            s0, t0 = np.ones(n_features, np.float32), np.zeros(n_features, np.float32)
        s1, t1 = _affine(s, "features.3")
        s2, t2 = _affine(s, "features.7")
        arrays = (
            s0,
            t0,
            s["features.0.weight"][:, 0, :],
            s["features.0.bias"],
            s1,
            t1,
            s["features.4.weight"],
            s["features.4.bias"],
            s2,
            t2,
            s["head.weight"],
            s["head.bias"],
        )
        return cls(n_features, tuple(np.ascontiguousarray(a, np.float32) for a in arrays))

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """(n, k) MNF features -> (n, classes) float32 probabilities."""
        f = np.ascontiguousarray(features, np.float32)
        out = np.empty((f.shape[0], self.arrays[-1].size), np.float32)
        _forward(f, *self.arrays, out)
        return out
