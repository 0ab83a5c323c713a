"""The object's material from its mean spectrum: a linear discriminant over pieces, not pixels.

Why a second classifier. The pixel network decides every pixel from that pixel's noisy spectrum,
and the object stage then averages those decisions. For black cloth that is the wrong order: a
black piece reflects a few per cent, so each pixel's fibre signature (weak NIR absorptions under
the dye) sits at or below the pixel noise, and averaging thousands of uncertain pixel decisions
does not recover what averaging the spectra first would. Averaging first raises the SNR by the
square root of the pixel count (a 50 mm piece has ~5000 pixels: ~70x), after which a linear rule
separates the fibres. Measured on simulated scenes (docs/perception-classifiers.md, "The default
models"): black pieces of unseen samples were labelled right ~76 % of the time by averaged pixel decisions and ~100 % by a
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

Two kinds, both saved as MODEL_DIR/objects.npz (`load_object_model`):

* `ObjectSpectrumModel` with input "mnf": one discriminant on the piece's mean MNF features, one
  class per fibre; what `spectralgrasp train` fits alongside the pixel network.
* `DyeGatedObjectModel` (`spectralgrasp train-objects`; the shipped default): on the log of the
  piece's mean reflectance over all bands, P(fibre | x) = sum over dyes d of P(d | x) P(fibre | x, d),
  a discriminant over dyes (the gate) and one over fibres per dye (the experts), each with its own
  shared covariance. Why the log: dye and fibre absorb in the same layer, so (Kubelka-Munk) their
  absorptions add and, for dark cloth, the reflectance is close to a dye factor times a fibre
  factor; the log makes that a sum a linear rule can take the dye out of. Why one expert per dye:
  the scatter of black pieces (dye load, moisture, at a few per cent reflectance) is nothing like
  that of white ones, and one covariance pooled over all dyes let the bright dyes' scatter set the
  black linen-acetate boundary. Telling the dye is easy (the visible spectrum differs grossly), so
  the gate is near-certain and the expert of the piece's own dye decides.

Measured on 384 black pieces of new samples (docs/perception-classifiers.md, "The object model
now"): mean MNF with one class per fibre 97.7 %, the gated model fitted on the shipped one's piece
set 100 %. Both are linear per piece; the mean of a few thousand pixels has ~1/70 of
one pixel's noise, so what limits them is how many different physical samples they were fitted on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spectralgrasp.errors import FieldError

INPUTS = ("mnf", "log_reflectance")
REFLECTANCE_FLOOR = 1e-4  # log input: a mean reflectance is never this low on cloth; keeps log finite


def model_input(mean_input: np.ndarray, input: str) -> np.ndarray:
    """What a discriminant of `input` kind is applied to: the means as they are ("mnf"), or the log
    of the mean reflectance ("log_reflectance")."""
    x = np.asarray(mean_input, np.float64)
    if input == "log_reflectance":
        x = np.log(np.maximum(x, REFLECTANCE_FLOOR))
    return x


@dataclass(frozen=True)
class ObjectSpectrumModel:
    """A piece's mean input vector (k,) -> class probabilities (C,): one linear discriminant."""

    labels: tuple[str, ...]
    coef: np.ndarray  # (C, k) float64
    intercept: np.ndarray  # (C,) float64
    n_train_objects: int = 0
    input: str = "mnf"  # one of INPUTS: what the mean is taken of (module docstring)

    def __post_init__(self) -> None:
        if self.input not in INPUTS:
            raise FieldError("object model", "input", f"unknown input {self.input!r}", f"one of {list(INPUTS)}")

    @property
    def n_features(self) -> int:
        return int(self.coef.shape[1])

    def transform(self, mean_input: np.ndarray) -> np.ndarray:
        return model_input(mean_input, self.input)

    def predict_proba(self, mean_input: np.ndarray) -> np.ndarray:
        """(n, k) or (k,) mean inputs (MNF features or reflectance, per `input`) -> (n, C) or (C,)."""
        x = self.transform(mean_input)
        if x.shape[-1] != self.n_features:
            raise FieldError(
                "object model",
                "n_features",
                f"got {x.shape[-1]} values, the model takes {self.n_features} ({self.input})",
                "use the MNF of the same model dir"
                if self.input == "mnf"
                else "classify cubes of the camera the object model was fitted on",
            )
        s = x @ self.coef.T + self.intercept
        s = s - s.max(axis=-1, keepdims=True)
        e = np.exp(s)
        return e / e.sum(axis=-1, keepdims=True)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "labels": np.array(self.labels),
            "coef": self.coef,
            "intercept": self.intercept,
            "n_train_objects": np.array(self.n_train_objects),
            "input": np.array(self.input),
        }

    @classmethod
    def from_arrays(cls, z, source: str = "objects.npz", prefix: str = "") -> "ObjectSpectrumModel":
        try:
            labels = tuple(str(v) for v in z[prefix + "labels"])
            coef = np.asarray(z[prefix + "coef"], np.float64)
            intercept = np.asarray(z[prefix + "intercept"], np.float64)
            n = int(z["n_train_objects"])
        except KeyError as e:
            raise FieldError(source, str(e).strip("'"), "missing", "retrain the model") from e
        kind = str(z["input"]) if "input" in _keys(z) else "mnf"  # files from before the log input: MNF
        if (
            coef.ndim != 2
            or coef.shape[0] != len(labels)
            or intercept.shape != (len(labels),)
            or not np.all(np.isfinite(coef))
            or not np.all(np.isfinite(intercept))
        ):
            raise FieldError(
                source,
                prefix + "coef",
                f"shapes {coef.shape} / {intercept.shape} do not fit {len(labels)} classes, or are not finite",
                "retrain the model",
            )
        if kind not in INPUTS:
            raise FieldError(source, "input", f"unknown input {kind!r}", f"one of {list(INPUTS)}: retrain")
        return cls(labels, coef, intercept, n, kind)


def _keys(z) -> set[str]:
    return set(z.files) if hasattr(z, "files") else set(z.keys())


@dataclass(frozen=True)
class DyeGatedObjectModel:
    """P(label | x) = sum_d P(dye d | x) P(label | x, dye d): a gate over dyes, an expert per dye
    (module docstring: why). Same interface as ObjectSpectrumModel."""

    gate: ObjectSpectrumModel  # labels: the dyes
    experts: tuple[ObjectSpectrumModel, ...]  # experts[d]: the labels, fitted on pieces of dye d

    def __post_init__(self) -> None:
        if len(self.experts) != len(self.gate.labels) or not self.experts:
            raise FieldError(
                "object model",
                "experts",
                f"{len(self.experts)} experts for {len(self.gate.labels)} dyes",
                "one expert per dye of the gate",
            )
        for e in self.experts:
            if e.labels != self.experts[0].labels or e.n_features != self.gate.n_features or e.input != self.gate.input:
                raise FieldError(
                    "object model",
                    "experts",
                    "experts differ in labels, inputs or input kind",
                    "fit them together with fit_dye_gated_model",
                )

    @property
    def labels(self) -> tuple[str, ...]:
        return self.experts[0].labels

    @property
    def input(self) -> str:
        return self.gate.input

    @property
    def n_features(self) -> int:
        return self.gate.n_features

    @property
    def n_train_objects(self) -> int:
        return self.gate.n_train_objects

    def predict_proba(self, mean_input: np.ndarray) -> np.ndarray:
        g = self.gate.predict_proba(mean_input)  # (..., D)
        return sum(g[..., d, None] * e.predict_proba(mean_input) for d, e in enumerate(self.experts))

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "kind": np.array("dye_gated"),
            "labels": np.array(self.labels),
            "input": np.array(self.input),
            "n_train_objects": np.array(self.n_train_objects),
            "gate_labels": np.array(self.gate.labels),
            "gate_coef": self.gate.coef,
            "gate_intercept": self.gate.intercept,
            "expert_coef": np.stack([e.coef for e in self.experts]),
            "expert_intercept": np.stack([e.intercept for e in self.experts]),
        }

    @classmethod
    def from_arrays(cls, z, source: str = "objects.npz") -> "DyeGatedObjectModel":
        gate = ObjectSpectrumModel.from_arrays(z, source, prefix="gate_")
        try:
            coef, icpt = np.asarray(z["expert_coef"], np.float64), np.asarray(z["expert_intercept"], np.float64)
            labels = tuple(str(v) for v in z["labels"])
        except KeyError as e:
            raise FieldError(source, str(e).strip("'"), "missing", "run `spectralgrasp train-objects` again") from e
        want = (len(gate.labels), len(labels), gate.n_features)
        if (
            coef.shape != want
            or icpt.shape != want[:2]
            or not (np.all(np.isfinite(coef)) and np.all(np.isfinite(icpt)))
        ):
            raise FieldError(
                source,
                "expert_coef",
                f"shape {coef.shape} / {icpt.shape}, expected {want} (dyes, labels, inputs), or not finite",
                "run `spectralgrasp train-objects` again",
            )
        experts = tuple(
            ObjectSpectrumModel(labels, coef[d], icpt[d], gate.n_train_objects, gate.input) for d in range(want[0])
        )
        return cls(gate, experts)


def load_object_model(z, source: str = "objects.npz"):
    """The model saved in an objects.npz (either kind)."""
    if "kind" in _keys(z) and str(z["kind"]) == "dye_gated":
        return DyeGatedObjectModel.from_arrays(z, source)
    return ObjectSpectrumModel.from_arrays(z, source)


def fit_object_model(
    mean_input: np.ndarray, y: np.ndarray, labels: tuple[str, ...], input: str = "mnf"
) -> ObjectSpectrumModel:
    """Fit on one row of mean inputs per training piece (MNF features, or reflectance for input
    "log_reflectance": the log is taken here); `y` indexes `labels`."""
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

    if input not in INPUTS:
        raise FieldError("object model", "input", f"unknown input {input!r}", f"one of {list(INPUTS)}")
    y = np.asarray(y, np.int64)
    x = model_input(mean_input, input)
    if x.ndim != 2 or x.shape[0] != y.size:
        raise FieldError("object model", "mean_input", f"expected (n, k) rows for {y.size} labels, got {x.shape}")
    counts = np.bincount(y, minlength=len(labels))
    if np.unique(y).size != len(labels) or counts.min() < 2:
        raise FieldError(
            "object model",
            "training pieces",
            f"need at least 2 pieces of every class, got counts {counts.tolist()} for {list(labels)}",
            "train on a dataset with more physical samples per class",
        )
    lda = LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto", priors=np.full(len(labels), 1.0 / len(labels)))
    lda.fit(x, y)
    coef, intercept = np.asarray(lda.coef_, np.float64), np.asarray(lda.intercept_, np.float64)
    if len(labels) == 2:  # scikit-learn gives one discriminant for two classes: as two score rows
        coef, intercept = np.vstack([-coef / 2, coef / 2]), np.array([-intercept[0] / 2, intercept[0] / 2])
    return ObjectSpectrumModel(tuple(labels), coef, intercept, int(y.size), input)


def fit_dye_gated_model(
    mean_reflectance: np.ndarray, y: np.ndarray, dye: np.ndarray, labels: tuple[str, ...], dyes: tuple[str, ...]
) -> DyeGatedObjectModel:
    """The gate on all pieces (class = dye), an expert per dye on that dye's pieces (class = label).
    `y` indexes `labels`, `dye` indexes `dyes`; every dye needs 2 pieces of every label."""
    dye = np.asarray(dye, np.int64)
    y = np.asarray(y, np.int64)
    gate = fit_object_model(mean_reflectance, dye, tuple(dyes), input="log_reflectance")
    experts = []
    for d, name in enumerate(dyes):
        try:
            experts.append(
                fit_object_model(
                    np.asarray(mean_reflectance)[dye == d], y[dye == d], tuple(labels), input="log_reflectance"
                )
            )
        except FieldError as e:
            raise FieldError(
                "object model",
                f"training pieces of dye {name!r}",
                e.problem,
                "every dye needs at least 2 pieces of every fibre",
            ) from e
    return DyeGatedObjectModel(gate, tuple(experts))


__all__ = [
    "ObjectSpectrumModel",
    "DyeGatedObjectModel",
    "fit_object_model",
    "fit_dye_gated_model",
    "load_object_model",
    "model_input",
    "INPUTS",
]
