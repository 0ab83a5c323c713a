"""Boulch, Audebert & Le Saux 2017, "Autoencodeurs pour la visualisation d'images hyperspectrales"
(GRETSI 2017).

A 1-D autoencoder on one pixel's spectrum whose code also feeds a classifier, trained
semi-supervised: the reconstruction loss is taken on every pixel, labelled or not
(`aux_loss`), the cross entropy on the labelled ones, both at every step. Encoder: two 1-D
convolution + max-pooling stages and a linear layer to a small code; decoder: linear layers back to
the spectrum; classifier: one linear layer on the code. Sizes are ours (16 and 32 channels,
code 32) for k MNF components instead of the raw bands.
"""

from __future__ import annotations

import torch
from torch import nn

from spectralgrasp.perception.models import ModelSpec
from spectralgrasp.perception.models.standardise import InputStandardise, Standardised

CODE = 32
RECONSTRUCTION_WEIGHT = 1.0


class Boulch2017(Standardised):
    def __init__(self, n_features: int, n_classes: int, code: int = CODE):
        super().__init__()
        self.standardise = InputStandardise(n_features)
        length = n_features // 2 // 2
        self.encoder = nn.Sequential(
            nn.Conv1d(1, 16, 3, padding=1),
            nn.ReLU(),
            nn.MaxPool1d(2),
            nn.Conv1d(16, 32, 3, padding=1),
            nn.ReLU(),
            nn.MaxPool1d(2),
            nn.Flatten(),
            nn.Linear(32 * length, code),
            nn.ReLU(),
        )
        self.decoder = nn.Sequential(nn.Linear(code, 64), nn.ReLU(), nn.Linear(64, n_features))
        self.head = nn.Linear(code, n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(self.standardise(x).unsqueeze(1)))

    def aux_loss(self, x: torch.Tensor) -> torch.Tensor:
        z = self.standardise(x)
        return RECONSTRUCTION_WEIGHT * nn.functional.mse_loss(self.decoder(self.encoder(z.unsqueeze(1))), z)


SPEC = ModelSpec(
    "boulch2017",
    "spectrum",
    1,
    "Boulch, Audebert & Le Saux 2017, GRETSI (1-D semi-supervised autoencoder)",
    Boulch2017,
    "1-D conv autoencoder + classifier on the code, reconstruction + cross entropy",
)
