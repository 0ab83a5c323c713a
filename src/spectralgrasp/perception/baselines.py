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
    """PCA (optional) + QDA over pixel spectra; `fit(pixels, labels)` then `predict_proba(cube, mask)`.

    Fitting uses scikit-learn; the fitted model is kept as plain arrays (`to_arrays` /
    `from_arrays`, what the CLI saves) and predicts with numpy: QDA's log-posterior is
    -1/2 |(x - mu_k) R_k S_k^-1/2|^2 - 1/2 sum log S_k + log prior_k, then a softmax.
    """

    labels: tuple[str, ...] = ()
    n_components: int | None = 20  # None or >= the band count: no PCA
    reg_param: float = 0.05
    log_input: bool = False  # classify log reflectance (brightness ratios, e.g. RGB)
    wavelength_nm: np.ndarray | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def fit(
        self,
        pixels: np.ndarray,
        class_index: np.ndarray,
        labels: Sequence[str],
        wavelength_nm: np.ndarray | None = None,
    ) -> "GaussianPixelClassifier":
        """pixels (n, B); class_index (n,) into `labels`."""
        from sklearn.decomposition import PCA
        from sklearn.discriminant_analysis import QuadraticDiscriminantAnalysis

        x = np.asarray(pixels, np.float32)
        y = np.asarray(class_index)
        if x.ndim != 2 or y.shape != (x.shape[0],) or x.shape[0] == 0:
            raise FieldError(
                "GaussianPixelClassifier.fit",
                "pixels",
                f"need (n, B) pixels and (n,) labels, got {x.shape} and {y.shape}",
            )
        self.labels = tuple(labels)
        self.wavelength_nm = None if wavelength_nm is None else np.asarray(wavelength_nm, np.float64)
        xx = np.log(np.maximum(x, 1e-3)) if self.log_input else x
        arr: dict[str, np.ndarray] = {"n_bands": np.array(x.shape[1])}
        if self.n_components is not None and self.n_components < x.shape[1]:
            pca = PCA(self.n_components, random_state=0).fit(xx)
            arr["pca_mean"], arr["pca_components"] = pca.mean_.astype(np.float32), pca.components_.astype(np.float32)
            xx = pca.transform(xx)
        qda = QuadraticDiscriminantAnalysis(reg_param=self.reg_param).fit(xx, y)
        arr["classes"] = qda.classes_.astype(np.int64)
        arr["means"] = np.asarray(qda.means_, np.float64)
        arr["whiten"] = np.stack([r * (s**-0.5) for r, s in zip(qda.rotations_, qda.scalings_)])
        arr["log_norm"] = np.array([-0.5 * np.sum(np.log(s)) for s in qda.scalings_]) + np.log(qda.priors_)
        arr["log_input"] = np.array(self.log_input)
        self.arrays = arr
        return self

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = dict(self.arrays)
        if self.wavelength_nm is not None:
            out["wavelength_nm"] = self.wavelength_nm
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], labels: Sequence[str]) -> "GaussianPixelClassifier":
        need = ("n_bands", "classes", "means", "whiten", "log_norm")
        miss = [k for k in need if k not in arrays]
        if miss:
            raise FieldError("GaussianPixelClassifier", miss[0], "missing from the saved model", "retrain and save it")
        a = {k: np.asarray(v) for k, v in arrays.items()}
        wl = a.pop("wavelength_nm", None)
        return cls(labels=tuple(labels), log_input=bool(a.get("log_input", False)), wavelength_nm=wl, arrays=a)

    def log_posterior(self, x: np.ndarray) -> np.ndarray:
        a = self.arrays
        x = np.asarray(x, np.float32)
        if bool(a.get("log_input", False)):
            x = np.log(np.maximum(x, 1e-3))
        if "pca_components" in a:
            x = (x - a["pca_mean"]) @ a["pca_components"].T
        x = x.astype(np.float64)
        out = np.empty((x.shape[0], a["means"].shape[0]))
        for k in range(a["means"].shape[0]):
            z = (x - a["means"][k]) @ a["whiten"][k]
            out[:, k] = -0.5 * np.einsum("ij,ij->i", z, z) + a["log_norm"][k]
        return out

    def predict_proba(self, cube: Any, mask: np.ndarray | None = None) -> PixelProbabilities:
        if not self.arrays:
            raise FieldError("GaussianPixelClassifier", "model", "not fitted", "call fit() first")
        h, w, b = cube.reflectance.shape
        n_in = int(self.arrays["n_bands"])
        if b != n_in:
            raise FieldError(
                "GaussianPixelClassifier",
                "bands",
                f"the cube has {b} bands, the model was trained on {n_in}",
                "use a cube from the camera and band range the model was trained on",
            )
        x, m = _pixels(cube, mask)
        out = np.full((h, w, len(self.labels)), np.nan, np.float32)
        if x.shape[0]:
            lp = self.log_posterior(x)
            lp -= lp.max(axis=1, keepdims=True)
            p = np.exp(lp)
            p /= p.sum(axis=1, keepdims=True)
            full = np.zeros((p.shape[0], len(self.labels)), np.float32)
            full[:, self.arrays["classes"]] = p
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
