"""Classical references for the classifier comparison: an RBF SVM and a random forest (scikit-learn).

They are the floor every network in the hyperspectral literature is measured against (an RBF SVM on
the standardised bands is the usual one; Melgani & Bruzzone 2004, IEEE TGRS 42(8)), so a network that
does not beat them has not earned its cost. Each is tuned by a grid search whose score is the
average accuracy (AA, the mean of per-class recalls, as the networks' early stopping uses), on the
training side of the split only:

* one labelled image (a benchmark scene): stratified k-fold cross-validation over the training and
  validation pixels together, then refitted on all of them with the best parameters. The networks
  learn from the training pixels and use the validation pixels to stop, so the classical models see
  the same pixels, and more of them as training data: a stricter floor, not a weaker one.
* a dataset by physical sample (the simulated world): the validation split is the one held-out
  fold (`PredefinedSplit`), and the final model is fitted on the training split only, as the
  networks are. Pixel folds would put pixels of one physical sample on both sides, and reward
  parameters that memorise samples.

Pools are capped per class (`ClassicalConfig.max_train_per_class`): an SVM's fit grows ~n^2, and a
few thousand pixels per class are plenty for a kernel method; the cap is stated in the results.
Class weights are balanced (rare classes count as much as common ones, as the networks' balanced
batches do).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from spectralgrasp.errors import FieldError

CLASSICAL_NAMES = ("svm", "rf")
SOURCES = {
    "svm": "RBF support vector machine (scikit-learn SVC), C and gamma by grid search",
    "rf": "random forest (scikit-learn), 500 trees, max_features and min_samples_leaf by grid search",
}


@dataclass(frozen=True)
class ClassicalConfig:
    model: str = "svm"
    seed: int = 0
    max_train_per_class: int = 2000
    folds: int = 3  # stratified folds on one labelled image
    # gamma as multiples of 1 / n_features (scikit-learn's "scale" for unit-variance features)
    svm_c: tuple[float, ...] = (1.0, 10.0, 100.0, 1000.0, 10000.0)
    svm_gamma_scale: tuple[float, ...] = (0.1, 0.3, 1.0, 3.0, 10.0)
    rf_trees: int = 500
    rf_max_features: tuple[str | float, ...] = ("sqrt", 0.1, 0.3)
    rf_min_samples_leaf: tuple[int, ...] = (1, 3)
    n_jobs: int = 2

    def __post_init__(self) -> None:
        if self.model not in CLASSICAL_NAMES:
            raise FieldError(
                "classical",
                "model",
                f"unknown classical model {self.model!r}",
                f"choose one of {list(CLASSICAL_NAMES)}",
            )
        if self.max_train_per_class < 2 or self.folds < 2:
            raise FieldError(
                "classical",
                "max_train_per_class",
                "needs at least 2 pixels per class and 2 folds",
                "raise max_train_per_class / folds",
            )

    @classmethod
    def quick(cls, **kw) -> "ClassicalConfig":
        base: dict[str, Any] = dict(
            max_train_per_class=200,
            svm_c=(10.0, 1000.0),
            svm_gamma_scale=(0.3, 3.0),
            rf_trees=60,
            rf_max_features=("sqrt", 0.3),
            rf_min_samples_leaf=(1,),
        )
        base.update(kw)
        return cls(**base)


@dataclass
class ClassicalResult:
    estimator: Any  # the refitted scikit-learn estimator
    best_params: dict[str, Any]
    cv_aa: float  # the grid search's best mean AA
    n_train: int
    classes: np.ndarray  # the class indices the estimator knows (columns of predict_proba)
    fit_s: float
    grid: list[dict[str, Any]] = field(default_factory=list)  # every candidate's parameters and score

    def run(self, n_classes: int) -> Callable[[np.ndarray], np.ndarray]:
        """features (N, k) -> class probabilities (N, n_classes), for perception.train.evaluate."""

        def run(x: np.ndarray) -> np.ndarray:
            out = np.zeros((x.shape[0], n_classes), np.float32)
            if x.shape[0]:
                out[:, self.classes] = self.estimator.predict_proba(np.asarray(x, np.float64))
            return out

        return run


def _cap(x: np.ndarray, y: np.ndarray, cap: int, rng: np.random.Generator) -> np.ndarray:
    keep = []
    for c in np.unique(y):
        idx = np.flatnonzero(y == c)
        keep.append(idx if idx.size <= cap else np.sort(rng.choice(idx, cap, replace=False)))
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, np.int64)


def fit_classical(
    train_x: np.ndarray,
    train_y: np.ndarray,
    val_x: np.ndarray,
    val_y: np.ndarray,
    cfg: ClassicalConfig,
    by_sample: bool,
) -> ClassicalResult:
    """Tune and fit `cfg.model` on (train, validation) pixel features (module docstring).

    `by_sample`: the validation split holds other physical samples than training (a dataset), so it
    is used as the one held-out fold; otherwise folds are drawn over both splits' pixels."""
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.model_selection import GridSearchCV, PredefinedSplit, StratifiedKFold
    from sklearn.svm import SVC

    rng = np.random.default_rng([cfg.seed, 31])
    x = np.concatenate([train_x, val_x]).astype(np.float64)
    y = np.concatenate([train_y, val_y]).astype(np.int64)
    is_val = np.concatenate([np.zeros(len(train_y), bool), np.ones(len(val_y), bool)])
    keep = np.sort(
        np.concatenate(
            [
                np.flatnonzero(~is_val)[_cap(x[~is_val], y[~is_val], cfg.max_train_per_class, rng)],
                np.flatnonzero(is_val)[_cap(x[is_val], y[is_val], cfg.max_train_per_class, rng)],
            ]
        )
    )
    x, y, is_val = x[keep], y[keep], is_val[keep]
    if np.unique(y).size < 2:
        raise FieldError(
            "classical",
            "pixels",
            f"{np.unique(y).size} class in the training pixels",
            "a classifier needs at least two classes",
        )
    k = x.shape[1]
    if cfg.model == "svm":
        est = SVC(kernel="rbf", class_weight="balanced", probability=True, random_state=cfg.seed)
        grid = {"C": list(cfg.svm_c), "gamma": [g / k for g in cfg.svm_gamma_scale]}
    else:
        est = RandomForestClassifier(
            n_estimators=cfg.rf_trees, class_weight="balanced", random_state=cfg.seed, n_jobs=cfg.n_jobs
        )
        grid = {"max_features": list(cfg.rf_max_features), "min_samples_leaf": list(cfg.rf_min_samples_leaf)}
    held_out = by_sample and is_val.any() and (~is_val).any()  # validation is the one held-out fold
    if held_out:
        cv: Any = PredefinedSplit(np.where(is_val, 0, -1))
    else:
        cv = StratifiedKFold(cfg.folds, shuffle=True, random_state=cfg.seed)
    t0 = time.perf_counter()
    search = GridSearchCV(
        est, grid, scoring="balanced_accuracy", cv=cv, refit=False, n_jobs=cfg.n_jobs if cfg.model == "svm" else 1
    )
    with warnings.catch_warnings():
        # a class with fewer pixels than folds (Indian Pines' Oats: 2 of 20 in a 10 % split) is
        # absent from some folds; scikit-learn warns and scores the fold without it
        warnings.simplefilter("ignore", UserWarning)
        search.fit(x, y)
    best = dict(search.best_params_)
    final = est.set_params(**best)
    if held_out:
        final.fit(x[~is_val], y[~is_val])  # a dataset: fitted on the training samples, as the networks are
        n_train = int((~is_val).sum())
    else:
        final.fit(x, y)
        n_train = int(y.size)
    res = search.cv_results_
    table = [
        {
            "params": {kk: (float(v) if isinstance(v, (float, np.floating)) else v) for kk, v in p.items()},
            "aa": float(s),
        }
        for p, s in zip(res["params"], res["mean_test_score"])
    ]
    return ClassicalResult(
        final,
        best,
        float(search.best_score_),
        n_train,
        np.asarray(final.classes_, np.int64),
        time.perf_counter() - t0,
        table,
    )


__all__ = ["CLASSICAL_NAMES", "SOURCES", "ClassicalConfig", "ClassicalResult", "fit_classical"]
