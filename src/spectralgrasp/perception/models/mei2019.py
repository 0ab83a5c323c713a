"""Mei et al. 2019, "Unsupervised spatial-spectral feature learning by 3D convolutional autoencoder
for hyperspectral classification" (IEEE TGRS 57(9), 6808-6820).

A 3-D convolutional autoencoder on S x S x L patches, trained without labels to reconstruct its
input, whose encoder then feeds a classifier. Encoder: 3-D convolutions with ReLU and spectral
max pooling; decoder: 3-D transposed convolutions back to the patch. Pre-training minimises the
reconstruction error on unlabelled training pixels (`pretrain_loss`); the classification stage
then trains a fully connected layer on the encoder's code with the encoder fine-tuned (the paper
also evaluates a frozen encoder; fine-tuning is the stronger of its variants). Sizes are ours and
small: 8 and 16 channels, kernels 3 x 3 x 7 and 3 x 3 x 3 (same padding), spectral pooling 2 after
each, on 5 x 5 patches of MNF components instead of the raw bands.
"""

from __future__ import annotations

import torch
from torch import nn

from spectralgrasp.perception.models import ModelSpec
from spectralgrasp.perception.models.standardise import InputStandardise, Standardised

PATCH_PX = 5


class Mei2019(Standardised):
    def __init__(self, n_features: int, n_classes: int, patch_px: int = PATCH_PX):
        super().__init__()
        self.n_features = n_features
        self.standardise = InputStandardise(n_features)
        self.encoder = nn.Sequential(
            nn.Conv3d(1, 8, (7, 3, 3), padding=(3, 1, 1)),
            nn.ReLU(),
            nn.MaxPool3d((2, 1, 1)),
            nn.Conv3d(8, 16, (3, 3, 3), padding=(1, 1, 1)),
            nn.ReLU(),
            nn.MaxPool3d((2, 1, 1)),
        )
        length = n_features // 2 // 2
        self.decoder = nn.Sequential(
            nn.ConvTranspose3d(16, 8, (2, 1, 1), stride=(2, 1, 1)),
            nn.ReLU(),
            nn.ConvTranspose3d(8, 1, (2, 1, 1), stride=(2, 1, 1)),
        )
        self.decoded_length = length * 4
        self.head = nn.Linear(16 * length * patch_px * patch_px, n_classes)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(self.standardise(x).unsqueeze(1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.encode(x).flatten(1))

    def pretrain_loss(self, x: torch.Tensor) -> torch.Tensor:
        rec = self.decoder(self.encode(x)).squeeze(1)
        return nn.functional.mse_loss(rec, self.standardise(x)[:, : self.decoded_length])


SPEC = ModelSpec(
    "mei2019",
    "patch",
    PATCH_PX,
    "Mei et al. 2019, IEEE TGRS 57(9) 6808 (3-D conv autoencoder)",
    Mei2019,
    "3-D conv autoencoder on 5 x 5 patches, pre-trained, then encoder + linear classifier",
)
