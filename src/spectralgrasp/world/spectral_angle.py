"""Nearest-class-mean classifier by spectral angle (pure numpy).

The spectral angle arccos(<x, m> / (|x| |m|)) ignores overall brightness (illumination, exposure,
distance), so it compares spectral *shape* only (Kruse et al. 1993, the SAM classifier). Works on
spectra of any length: reflectance, noisy cube pixels, MNF features, or RGB triplets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spectralgrasp.errors import FieldError

_EPS = 1e-12


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), _EPS)


@dataclass(frozen=True)
class ClassMeans:
    """Per-class mean spectra (rows of `means`, in the order of `classes`)."""

    classes: np.ndarray  # (n_classes,) the labels, sorted
    means: np.ndarray  # (n_classes, n_features)

    def angles_rad(self, spectra: np.ndarray) -> np.ndarray:
        """Spectral angle of each spectrum (..., n_features) to each class mean -> (..., n_classes)."""
        x = _unit(np.asarray(spectra, float))
        cos = x @ _unit(self.means).T
        return np.arccos(np.clip(cos, -1.0, 1.0))

    def predict(self, spectra: np.ndarray) -> np.ndarray:
        """Label of the class mean at the smallest spectral angle, shape spectra.shape[:-1]."""
        return self.classes[np.argmin(self.angles_rad(spectra), axis=-1)]


def fit_class_means(spectra: np.ndarray, labels: np.ndarray) -> ClassMeans:
    """Class means of `spectra` (n, n_features) grouped by `labels` (n,).

    Each spectrum is normalised to unit length before averaging, so bright samples do not dominate a
    mean that is only ever used through angles.
    """
    x = np.asarray(spectra, float)
    y = np.asarray(labels)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise FieldError(
            "world.spectral_angle.fit_class_means",
            "spectra",
            f"need spectra (n, n_features) and labels (n,); got {x.shape} and {y.shape}",
        )
    if x.shape[0] == 0:
        raise FieldError("world.spectral_angle.fit_class_means", "spectra", "no spectra to fit")
    classes = np.unique(y)
    xu = _unit(x)
    means = np.stack([xu[y == c].mean(axis=0) for c in classes])
    return ClassMeans(classes=classes, means=means)
