"""The object's material from its mean spectrum: a linear discriminant over pieces, not pixels.

Why a second classifier. The pixel network decides every pixel from that pixel's noisy spectrum,
and the object stage then averages those decisions. For black cloth that is the wrong order: a
black piece reflects a few per cent, so each pixel's fibre signature (weak NIR absorptions under
the dye) sits at or below the pixel noise, and averaging thousands of uncertain pixel decisions
does not recover what averaging the spectra first would. Averaging first raises the SNR by the
square root of the pixel count (a 50 mm piece has ~5000 pixels: ~70x), after which a linear rule
separates the fibres. Measured on simulated scenes (docs/perception-scene.md): black pieces of
unseen samples were labelled right ~76 % of the time by averaged pixel decisions and ~100 % by a
discriminant on their mean MNF features, with the other dyes right either way.

What it is. Linear discriminant analysis (Fisher 1936; the shared-covariance Gaussian classifier,
Hastie, Tibshirani & Friedman, *Elements of Statistical Learning* 4.3) on the mean MNF features of
a piece's interior pixels, one row per visible training piece (never a pixel of a validation or
test sample); the within-class covariance is shrunk towards a scaled identity by the Ledoit-Wolf
rule (scikit-learn's `LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto")`), since there
are a few hundred pieces for 20-30 features; priors are equal (a bin is not likelier for being
common in the training scenes). At run time it is one small matrix product per object: class
probabilities = softmax(features @ coef.T + intercept).

MNF is linear, so the mean of a piece's MNF features is the MNF of its mean spectrum: the object
model needs no more than the features the pixel network already gets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spectralgrasp.errors import FieldError

MIN_INTERIOR_PX = 200  # a training piece with fewer interior pixels is a sliver: its mean is noise
INTERIOR_EROSION_PX = 2  # the same rim the object stage drops (perception.objects.ObjectConfig)


@dataclass(frozen=True)
class ObjectSpectrumModel:
    """Mean MNF features of a piece (k,) -> class probabilities (C,)."""

    labels: tuple[str, ...]
    coef: np.ndarray  # (C, k) float64
    intercept: np.ndarray  # (C,) float64
    n_train_objects: int = 0

    @property
    def n_features(self) -> int:
        return int(self.coef.shape[1])

    def predict_proba(self, mean_features: np.ndarray) -> np.ndarray:
        """(n, k) or (k,) mean features -> (n, C) or (C,) probabilities."""
        x = np.asarray(mean_features, np.float64)
        if x.shape[-1] != self.n_features:
            raise FieldError("object model", "n_features", f"got {x.shape[-1]} features, the model takes "
                             f"{self.n_features}", "use the MNF of the same model dir")
        s = x @ self.coef.T + self.intercept
        s = s - s.max(axis=-1, keepdims=True)
        e = np.exp(s)
        return e / e.sum(axis=-1, keepdims=True)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"labels": np.array(self.labels), "coef": self.coef, "intercept": self.intercept,
                "n_train_objects": np.array(self.n_train_objects)}

    @classmethod
    def from_arrays(cls, z, source: str = "objects.npz") -> "ObjectSpectrumModel":
        try:
            labels = tuple(str(v) for v in z["labels"])
            coef = np.asarray(z["coef"], np.float64)
            intercept = np.asarray(z["intercept"], np.float64)
            n = int(z["n_train_objects"])
        except KeyError as e:
            raise FieldError(source, str(e).strip("'"), "missing", "retrain the model") from e
        if coef.ndim != 2 or coef.shape[0] != len(labels) or intercept.shape != (len(labels),) \
                or not np.all(np.isfinite(coef)) or not np.all(np.isfinite(intercept)):
            raise FieldError(source, "coef", f"shapes {coef.shape} / {intercept.shape} do not fit {len(labels)} "
                             "classes, or are not finite", "retrain the model")
        return cls(labels, coef, intercept, n)


def fit_object_model(mean_features: np.ndarray, y: np.ndarray, labels: tuple[str, ...]) -> ObjectSpectrumModel:
    """Fit on one row of mean features per training piece; `y` indexes `labels`."""
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

    x = np.asarray(mean_features, np.float64)
    y = np.asarray(y, np.int64)
    present = np.unique(y)
    if x.ndim != 2 or x.shape[0] != y.size:
        raise FieldError("object model", "mean_features", f"expected (n, k) rows for {y.size} labels, got {x.shape}")
    if present.size != len(labels) or np.bincount(y, minlength=len(labels)).min() < 2:
        raise FieldError("object model", "training pieces", f"need at least 2 pieces of every class, got counts "
                         f"{np.bincount(y, minlength=len(labels)).tolist()} for {list(labels)}",
                         "train on a dataset with more physical samples per class")
    lda = LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto", priors=np.full(len(labels), 1.0 / len(labels)))
    lda.fit(x, y)
    coef, intercept = np.asarray(lda.coef_, np.float64), np.asarray(lda.intercept_, np.float64)
    if len(labels) == 2:  # scikit-learn gives one discriminant for two classes: as two score rows
        coef, intercept = np.vstack([-coef / 2, coef / 2]), np.array([-intercept[0] / 2, intercept[0] / 2])
    return ObjectSpectrumModel(tuple(labels), coef, intercept, int(y.size))


def piece_means(features: np.ndarray, instances: np.ndarray, targets: np.ndarray,
                min_px: int = MIN_INTERIOR_PX) -> tuple[np.ndarray, np.ndarray]:
    """(mean features (n, k), class (n,)) of every labelled piece of one image: the mean over its
    visible pixels minus a rim of INTERIOR_EROSION_PX (as the object stage aggregates), pieces with
    fewer than `min_px` such pixels left out. `targets` >= 0 marks the labelled pixels (their class)."""
    from scipy.ndimage import binary_erosion, find_objects

    rows, ys = [], []
    lab = np.where(targets >= 0, instances, -1).astype(np.int64)
    shifted = lab + 1  # find_objects wants labels >= 1
    for i, sl in enumerate(find_objects(shifted)):
        if sl is None:  # index i holds label i + 1, i.e. instance i
            continue
        sl = tuple(slice(max(s.start - 1, 0), s.stop + 1) for s in sl)
        m = shifted[sl] == i + 1
        inner = binary_erosion(np.pad(m, 1), iterations=INTERIOR_EROSION_PX)[1:-1, 1:-1]
        if inner.sum() < min_px:
            continue
        f = features[sl][inner]
        f = f[np.isfinite(f).all(axis=1)]
        cls = np.bincount(targets[sl][inner]).argmax()
        if f.shape[0] >= min_px:
            rows.append(f.astype(np.float64).mean(axis=0))
            ys.append(int(cls))
    k = features.shape[-1]
    return (np.array(rows).reshape(-1, k), np.array(ys, np.int64))


__all__ = ["ObjectSpectrumModel", "fit_object_model", "piece_means", "MIN_INTERIOR_PX"]
