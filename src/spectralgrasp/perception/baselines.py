"""Small pixel classifiers behind the `PixelClassifier` protocol, for tests and baselines.

* `GaussianPixelClassifier`: PCA to a few components, then quadratic discriminant analysis
  (scikit-learn; one Gaussian per class, regularised): real class probabilities, trains in a
  second on a few hundred thousand pixels. On the 3 channels of an RGB render it is the RGB
  pixel baseline of the recognition experiment (no PCA needed); on cube spectra it is a fallback
  when no trained spectral model is given.
* `FixedProbabilities`: returns probabilities it was given (for unit tests of the later stages).

Both take a cube-like object (`reflectance` (H, W, B), `valid`, `wavelength_nm`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.types import PixelProbabilities


def _pixels(cube: Any, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    m = cube.valid.copy() if mask is None else (np.asarray(mask, bool) & cube.valid)
    x = cube.reflectance[m]
    ok = np.isfinite(x).all(axis=1)
    if not ok.all():
        rr, cc = np.nonzero(m)
        m[rr[~ok], cc[~ok]] = False
        x = x[ok]
    return x, m


@dataclass
class GaussianPixelClassifier:
    """PCA (optional) + QDA over pixel spectra; `fit(pixels, labels)` then `predict_proba(cube, mask)`."""

    labels: tuple[str, ...] = ()
    n_components: int | None = 20  # None or >= the band count: no PCA
    reg_param: float = 0.05
    log_input: bool = False  # classify log reflectance (RGB: dark cloths differ in ratios)
    wavelength_nm: np.ndarray | None = None
    _pca: Any = field(default=None, repr=False)
    _qda: Any = field(default=None, repr=False)
    _classes: np.ndarray | None = field(default=None, repr=False)

    def _features(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float32)
        if self.log_input:
            x = np.log(np.maximum(x, 1e-3))
        return self._pca.transform(x) if self._pca is not None else x

    def fit(self, pixels: np.ndarray, class_index: np.ndarray, labels: Sequence[str],
            wavelength_nm: np.ndarray | None = None) -> "GaussianPixelClassifier":
        """pixels (n, B); class_index (n,) into `labels`."""
        from sklearn.decomposition import PCA
        from sklearn.discriminant_analysis import QuadraticDiscriminantAnalysis

        x = np.asarray(pixels, np.float32)
        y = np.asarray(class_index)
        if x.ndim != 2 or y.shape != (x.shape[0],) or x.shape[0] == 0:
            raise FieldError("GaussianPixelClassifier.fit", "pixels", f"need (n, B) pixels and (n,) labels, got "
                             f"{x.shape} and {y.shape}")
        self.labels = tuple(labels)
        self.wavelength_nm = None if wavelength_nm is None else np.asarray(wavelength_nm, np.float64)
        xx = np.log(np.maximum(x, 1e-3)) if self.log_input else x
        if self.n_components is not None and self.n_components < x.shape[1]:
            self._pca = PCA(self.n_components, random_state=0).fit(xx)
            xx = self._pca.transform(xx)
        self._qda = QuadraticDiscriminantAnalysis(reg_param=self.reg_param).fit(xx, y)
        self._classes = self._qda.classes_
        return self

    def predict_proba(self, cube: Any, mask: np.ndarray | None = None) -> PixelProbabilities:
        if self._qda is None:
            raise FieldError("GaussianPixelClassifier", "model", "not fitted", "call fit() first")
        h, w, b = cube.reflectance.shape
        n_in = self._pca.n_features_in_ if self._pca is not None else self._qda.n_features_in_
        if b != n_in:
            raise FieldError("GaussianPixelClassifier", "bands", f"the cube has {b} bands, the model was trained on "
                             f"{n_in}", "use a cube from the camera and band range the model was trained on")
        x, m = _pixels(cube, mask)
        out = np.full((h, w, len(self.labels)), np.nan, np.float32)
        if x.shape[0]:
            p = self._qda.predict_proba(self._features(x)).astype(np.float32)
            full = np.zeros((p.shape[0], len(self.labels)), np.float32)
            full[:, self._classes] = p
            out[m] = full
        return PixelProbabilities(out, m, self.labels)


@dataclass
class FixedProbabilities:
    """A classifier that returns the probability image it was built with (tests)."""

    probabilities: np.ndarray  # (H, W, C)
    labels: tuple[str, ...]

    def predict_proba(self, cube: Any, mask: np.ndarray | None = None) -> PixelProbabilities:
        m = cube.valid.copy() if mask is None else (np.asarray(mask, bool) & cube.valid)
        p = np.where(m[..., None], self.probabilities, np.nan).astype(np.float32)
        return PixelProbabilities(p, m, tuple(self.labels))


__all__ = ["GaussianPixelClassifier", "FixedProbabilities"]
