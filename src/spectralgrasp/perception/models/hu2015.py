"""Hu et al. 2015, "Deep convolutional neural networks for hyperspectral image classification"
(Journal of Sensors, 2015, 258619).

Five layers on one pixel's spectrum: input (n1 values) -> C1: 20 1-D kernels of size
k1 = ceil(n1 / 9) -> M2: max pooling of size k2 = ceil(k1 / 5) -> F3: 100 tanh units -> output with
softmax; tanh after C1 as well (the paper's activation). The paper feeds the raw bands (n1 = 200
for Indian Pines); here n1 is the number of MNF components, and the paper's size rules are applied
to it as they are (30 components: k1 = 4, k2 = 1).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from spectralgrasp.perception.models import ModelSpec
from spectralgrasp.perception.models.standardise import InputStandardise, Standardised


class Hu2015(Standardised):
    def __init__(self, n_features: int, n_classes: int, kernels: int = 20, hidden: int = 100):
        super().__init__()
        self.standardise = InputStandardise(n_features)
        k1 = math.ceil(n_features / 9)
        k2 = math.ceil(k1 / 5)
        self.conv = nn.Conv1d(1, kernels, k1)
        self.pool = nn.MaxPool1d(k2)
        length = (n_features - k1 + 1) // k2
        self.fc = nn.Linear(kernels * length, hidden)
        self.out = nn.Linear(hidden, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.pool(torch.tanh(self.conv(self.standardise(x).unsqueeze(1)))).flatten(1)
        return self.out(torch.tanh(self.fc(h)))


SPEC = ModelSpec(
    "hu2015",
    "spectrum",
    1,
    "Hu et al. 2015, J. Sensors 258619 (1-D CNN)",
    Hu2015,
    "1-D CNN: 20 kernels of ceil(n/9), max-pool ceil(k1/5), 100 tanh units",
)
