"""Ours: the paper's pixel classifier (SpectralGrasp, "Object Detection and Grasp Point Prediction").

Conv1d -> MaxPool1d -> ReLU -> BatchNorm1d, repeated, then flatten and one Linear layer, on the
spectrum of one pixel. The paper gives the layer order, not the sizes; these are ours, chosen for
CPU speed on ~30 MNF components: 2 blocks of 8 and 16 channels, kernel 3, pooling 2
(30 -> 15 -> 7 samples), Linear(16 * 7 -> classes). About 0.9 k parameters.
"""

from __future__ import annotations

import torch
from torch import nn

from spectralgrasp.perception.models import ModelSpec

CHANNELS = (8, 16)
KERNEL = 3


class OursNet(nn.Module):
    def __init__(self, n_features: int, n_classes: int, channels=CHANNELS, kernel: int = KERNEL):
        super().__init__()
        layers: list[nn.Module] = []
        c_in, length = 1, n_features
        for c in channels:
            layers += [nn.Conv1d(c_in, c, kernel, padding=kernel // 2), nn.MaxPool1d(2), nn.ReLU(), nn.BatchNorm1d(c)]
            c_in, length = c, length // 2
        self.features = nn.Sequential(*layers)
        self.head = nn.Linear(c_in * length, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x.unsqueeze(1)).flatten(1))


class OursDense(nn.Module):
    """The trained OursNet rewritten for inference, exactly (eval mode): each Conv1d is the dense
    matrix it is on a fixed-length input (one GEMM instead of a per-pixel convolution, which CPU
    runtimes run slowly on short signals with few channels), MaxPool1d(2) a reshape + max, and
    BatchNorm its per-channel affine map. Same outputs as OursNet.eval() to float rounding."""

    def __init__(self, net: OursNet, n_features: int):
        super().__init__()
        layers = list(net.features)
        self.dense = nn.ModuleList()
        self.scales, self.shifts, self.shapes = [], [], []
        c_in, length = 1, n_features
        for i in range(0, len(layers), 4):
            conv, bn = layers[i], layers[i + 3]
            with torch.no_grad():
                basis = torch.eye(c_in * length).reshape(-1, c_in, length)
                zero = conv(torch.zeros(1, c_in, length))
                w = conv(basis) - zero  # (c_in*L, c_out, L)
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


def inference_module(net: OursNet, n_features: int) -> nn.Module:
    return OursDense(net.eval(), n_features).eval()


SPEC = ModelSpec("ours", "spectrum", 1, "this paper (SpectralGrasp), Conv1d-MaxPool1d-ReLU-BatchNorm stack + Linear",
                 OursNet, "1-D CNN, 2 blocks (8, 16 channels), ~0.9 k parameters", inference_module)
