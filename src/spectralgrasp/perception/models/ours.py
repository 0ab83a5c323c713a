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


SPEC = ModelSpec("ours", "spectrum", 1, "this paper (SpectralGrasp), Conv1d-MaxPool1d-ReLU-BatchNorm stack + Linear",
                 OursNet, "1-D CNN, 2 blocks (8, 16 channels), ~0.9 k parameters")
