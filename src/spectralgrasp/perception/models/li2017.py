"""Li, Zhang & Shen 2017, "Spectral-spatial classification of hyperspectral imagery with 3D
convolutional neural network" (Remote Sensing 9(1), 67).

A 3-D CNN on the S x S x L neighbourhood of a pixel, no pooling: C1 with 2 kernels of 3 x 3 x 7
(spatial x spatial x spectral), ReLU; C2 with 4 kernels of 3 x 3 x 3, ReLU; then a fully connected
layer to the classes with softmax. With S = 5 the two valid 3 x 3 convolutions leave one spatial
sample. The paper works on the raw bands; here L is the number of MNF components (30 -> 24 -> 22
spectral samples). In torch's Conv3d the 4 kernels of C2 span both maps of C1 (the paper applies
each kernel to each map); that is the usual reading and keeps the model as small.
"""

from __future__ import annotations

import torch
from torch import nn

from spectralgrasp.perception.models import ModelSpec
from spectralgrasp.perception.models.standardise import InputStandardise, Standardised

PATCH_PX = 5


class Li2017(Standardised):
    def __init__(self, n_features: int, n_classes: int, patch_px: int = PATCH_PX):
        super().__init__()
        self.standardise = InputStandardise(n_features)
        k_spec = min(7, max(1, n_features - 2))
        self.c1 = nn.Conv3d(1, 2, (k_spec, 3, 3))
        self.c2 = nn.Conv3d(2, 4, (3, 3, 3))
        length = n_features - k_spec + 1 - 2
        side = patch_px - 4
        self.fc = nn.Linear(4 * length * side * side, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x (N, k, p, p)
        h = torch.relu(self.c1(self.standardise(x).unsqueeze(1)))
        h = torch.relu(self.c2(h))
        return self.fc(h.flatten(1))


SPEC = ModelSpec(
    "li2017",
    "patch",
    PATCH_PX,
    "Li, Zhang & Shen 2017, Remote Sensing 9(1) 67 (3-D CNN)",
    Li2017,
    "3-D CNN on 5 x 5 patches: 2 kernels 3x3x7, 4 kernels 3x3x3, fully connected",
)
