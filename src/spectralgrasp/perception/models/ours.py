"""Ours: the paper's pixel classifier (SpectralGrasp, "Object Detection and Grasp Point Prediction").

Conv1d -> MaxPool1d -> ReLU -> BatchNorm1d, repeated, then flatten and one Linear layer, on the
spectrum of one pixel. The paper gives the layer order, not the sizes; these are ours, chosen for
CPU speed on ~30 MNF components: 2 blocks of 8 and 16 channels, kernel 3, pooling 2
(30 -> 15 -> 7 samples), Linear(16 * 7 -> classes). 0.7 k (14 components) to 0.9 k (30) parameters.

In front of the stack, the input is standardised per MNF component (BatchNorm1d without learned
parameters: batch statistics in training, the running ones at evaluation). Why: MNF components
have unit noise variance, not unit signal variance; their signal variances run from ~1 to a few
hundred (the SNR eigenvalues), and one convolution kernel slides across all of them. Chosen on
validation over five seeds (`studies/ours_recipe_study.py`, docs/perception-classifiers.md); at
inference it is a fixed affine map folded into the first layer, so it costs nothing. Model dirs
saved before it (their state_dict has no `standardise.*`) load without it, as they were trained.
"""

from __future__ import annotations

import torch
from torch import nn

from spectralgrasp.perception.models import ModelSpec

CHANNELS = (8, 16)
KERNEL = 3


class OursNet(nn.Module):
    def __init__(
        self, n_features: int, n_classes: int, channels=CHANNELS, kernel: int = KERNEL, standardise: bool = True
    ):
        super().__init__()
        self.standardise = nn.BatchNorm1d(n_features, affine=False) if standardise else None
        layers: list[nn.Module] = []
        c_in, length = 1, n_features
        for c in channels:
            layers += [nn.Conv1d(c_in, c, kernel, padding=kernel // 2), nn.MaxPool1d(2), nn.ReLU(), nn.BatchNorm1d(c)]
            c_in, length = c, length // 2
        self.features = nn.Sequential(*layers)
        self.head = nn.Linear(c_in * length, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.standardise is not None:
            x = self.standardise(x)
        return self.head(self.features(x.unsqueeze(1)).flatten(1))

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        if self.standardise is not None and "standardise.running_mean" not in state_dict:
            self.standardise = None  # saved before the input standardisation: load it as it was trained
        return super().load_state_dict(state_dict, strict=strict, assign=assign)


def _after(standardise: nn.Module, conv: nn.Module, length: int):
    """x (n, 1, length) -> conv(standardise(x)): the first block's convolution on standardised input."""
    return lambda x: conv(standardise(x.reshape(-1, length)).reshape(-1, 1, length))


class OursDense(nn.Module):
    """The trained OursNet rewritten for inference, exactly (eval mode): each Conv1d is the dense
    matrix it is on a fixed-length input (one GEMM instead of a per-pixel convolution, which CPU
    runtimes run slowly on short signals with few channels), MaxPool1d(2) a reshape + max, and
    BatchNorm its per-channel affine map; the input standardisation is inside the first dense
    matrix (an affine map before a linear one). Same outputs as OursNet.eval() to float rounding."""

    def __init__(self, net: OursNet, n_features: int):
        super().__init__()
        net.eval()  # the probing below must see the running statistics, not a batch's
        layers = list(net.features)
        self.dense = nn.ModuleList()
        self.scales, self.shifts, self.shapes = [], [], []
        c_in, length = 1, n_features
        for i in range(0, len(layers), 4):
            conv, bn = layers[i], layers[i + 3]
            block_map = conv if i > 0 or net.standardise is None else _after(net.standardise, conv, length)
            with torch.no_grad():
                # the dense form of the affine map `block_map` (the convolution, after the input
                # standardisation in block 1): its value at 0 is the bias, its response to each unit
                # vector a column
                basis = torch.eye(c_in * length).reshape(-1, c_in, length)
                zero = block_map(torch.zeros(1, c_in, length))
                w = block_map(basis) - zero  # (c_in*L, c_out, L)
                keep = (length // 2) * 2  # MaxPool1d(2) drops an odd last sample
                w, b = w[:, :, :keep], zero[0, :, :keep]
                lin = nn.Linear(c_in * length, conv.out_channels * keep)
                lin.weight.copy_(w.reshape(c_in * length, -1).T)
                lin.bias.copy_(b.reshape(-1))
                scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
                shift = bn.bias - bn.running_mean * scale
            self.dense.append(lin)
            self.register_buffer(f"scale{i // 4}", scale.reshape(1, -1, 1).clone())
            self.register_buffer(f"shift{i // 4}", shift.reshape(1, -1, 1).clone())
            self.shapes.append((conv.out_channels, keep // 2))
            c_in, length = conv.out_channels, keep // 2
        self.head = net.head

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        for i, lin in enumerate(self.dense):
            c, half = self.shapes[i]
            h = lin(h).reshape(-1, c, half, 2).amax(dim=3)
            h = torch.relu(h) * getattr(self, f"scale{i}") + getattr(self, f"shift{i}")
            h = h.reshape(-1, c * half)
        return self.head(h)


class OursFolded(nn.Module):
    """OursDense with its element-wise passes folded away, exactly (eval mode), for ONNX Runtime:

    * MaxPool1d(2) of a dense layer's output is the element-wise max of two dense layers, one
      holding the even output positions, one the odd;
    * ReLU after the max is a max with 0 (max and ReLU commute);
    * BatchNorm after the ReLU is a per-feature affine map, folded into the next layer's weights
      and bias (W (s * z + t) + b = (W diag s) z + (W t + b)), or into the head after the last block.

    Per pixel: two GEMMs and one max per block, one GEMM for the head; no reshape, no reduction, no
    separate multiply or add over the activations (on 2 cores ~3x faster than OursDense in ONNX
    Runtime: `spectralgrasp bench --only classifier_throughput`)."""

    def __init__(self, dense: OursDense):
        super().__init__()
        weights, biases = [], []
        scale = shift = None  # the previous block's BatchNorm, per flattened feature
        for i, lin in enumerate(dense.dense):
            c, half = dense.shapes[i]
            w, b = lin.weight.detach().clone(), lin.bias.detach().clone()  # (c * 2 half, n_in)
            if scale is not None:
                b, w = b + w @ shift, w * scale[None, :]
            pos = torch.arange(c * half * 2).reshape(c, half, 2)  # output (channel, pooled sample, pair)
            for k in (0, 1):
                weights.append(w[pos[..., k].reshape(-1)].T.contiguous())
                biases.append(b[pos[..., k].reshape(-1)].contiguous())
            scale = getattr(dense, f"scale{i}").reshape(-1).repeat_interleave(half)
            shift = getattr(dense, f"shift{i}").reshape(-1).repeat_interleave(half)
        w, b = dense.head.weight.detach().clone(), dense.head.bias.detach().clone()
        if scale is not None:
            b, w = b + w @ shift, w * scale[None, :]
        for k, (wk, bk) in enumerate(zip(weights, biases)):
            self.register_buffer(f"w{k}", wk)
            self.register_buffer(f"b{k}", bk)
        self.register_buffer("w_head", w.T.contiguous())
        self.register_buffer("b_head", b.contiguous())
        self.n_blocks = len(dense.dense)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        for i in range(self.n_blocks):
            even = torch.addmm(getattr(self, f"b{2 * i}"), h, getattr(self, f"w{2 * i}"))
            odd = torch.addmm(getattr(self, f"b{2 * i + 1}"), h, getattr(self, f"w{2 * i + 1}"))
            h = torch.clamp_min(torch.maximum(even, odd), 0.0)
        return torch.addmm(self.b_head, h, self.w_head)


def inference_module(net: OursNet, n_features: int) -> nn.Module:
    """The trained net as the exact, faster OursFolded (what is exported to ONNX and run)."""
    return OursFolded(OursDense(net.eval(), n_features)).eval()


SPEC = ModelSpec(
    "ours",
    "spectrum",
    1,
    "this paper (SpectralGrasp), Conv1d-MaxPool1d-ReLU-BatchNorm stack + Linear",
    OursNet,
    "1-D CNN on standardised input, 2 blocks (8, 16 channels), < 1 k parameters",
    inference_module,
)
