"""Minimum noise fraction (Green et al. 1988; Lee, Woodyatt & Berman 1990), fitted once on training pixels.

MNF orders linear combinations of bands by signal-to-noise ratio instead of by variance (PCA):
with the signal covariance S and the noise covariance N of the spectra, the components are the
generalised eigenvectors  S v = lambda N v,  lambda = (signal + noise) / noise variance of the
component, largest first. Projecting onto the first k of them keeps the informative, low-noise
directions and drops the rest; the paper keeps ~30 % of the bands (through Spectral Python).

Noise is estimated the usual way (SPy's `noise_from_diffs`, Lee et al. 1990): the difference of two
horizontally neighbouring pixels of the same material holds no signal, only twice the noise, so
N = cov(x_i - x_j) / 2. Pairs are taken only where both pixels belong to the same class (a
material edge is signal, not noise).

Why our own: SPy inverts N by its eigen-decomposition; a band that never varies (a dead or clipped
sensor row, a band duplicated by resampling) makes N singular and SPy's whitening returns inf/NaN.
Here N is regularised before solving: N + eps * (trace N / bands) * I with eps = 1e-6, i.e. every
direction gets at least one millionth of the mean noise variance - negligible where N is well
conditioned, and it turns a zero-noise direction into a very-high-SNR one instead of a division by
zero. Stated, not hidden: `MNFTransform.regularisation`.

Component rule (stated in `MNFTransform.rule`): keep the components whose SNR lambda - 1 is at least
`min_snr` (default 1: signal variance at least the noise variance), at most `max_components`
(default 30: the CPU-speed budget, ~7 % of 448 bands and close to the paper's 30 % of a 100-band
cube) and at least `min_components` (4, the fewest the models' layers take). A fixed count or a fraction of the bands may be given instead.

The fitted transform is saved with the model and applied unchanged to every image (the public
release refitted MNF on each image, so train and test features differed). Applying it is one
matrix multiply: features = spectra @ A + b, with b = -mean @ A folded in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from spectralgrasp.errors import FieldError

REGULARISATION = 1e-6
MAX_COMPONENTS = 30
MIN_COMPONENTS = 4  # the fewest every model's layers take (two halvings by pooling: 4 -> 2 -> 1)
MIN_SNR = 1.0


@dataclass
class CovarianceAccumulator:
    """Running sum, sum of outer products and count of row vectors, so statistics over a dataset
    far larger than memory are accumulated block by block. Each block's products are computed in
    float32 (twice the speed of float64) on data shifted by the first block's mean, so the sums stay
    small and the float32 rounding does not swamp a variance that is tiny next to the mean
    (reflectance noise ~1e-3 on a mean ~0.5); the sums themselves are float64."""

    n_bands: int
    count: int = 0
    shift: np.ndarray | None = None
    total: np.ndarray | None = None
    outer: np.ndarray | None = None
    centred: bool = True  # False: the data is known to have zero mean (differences); no shift

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float32).reshape(-1, self.n_bands)
        if x.shape[0] == 0:
            return
        if self.total is None:
            self.shift = x.mean(axis=0, dtype=np.float64) if self.centred else np.zeros(self.n_bands)
            self.total = np.zeros(self.n_bands)
            self.outer = np.zeros((self.n_bands, self.n_bands))
        xs = x - self.shift.astype(np.float32)
        self.count += x.shape[0]
        self.total += xs.sum(axis=0, dtype=np.float64)
        self.outer += (xs.T @ xs).astype(np.float64)

    def mean_cov(self) -> tuple[np.ndarray, np.ndarray]:
        if self.count < 2 or self.total is None:
            raise FieldError(
                "mnf",
                "pixels",
                f"need at least 2 samples to estimate a covariance, got {self.count}",
                "give the fit more training pixels",
            )
        m = self.total / self.count
        cov = (self.outer - self.count * np.outer(m, m)) / (self.count - 1)
        return self.shift + m, (cov + cov.T) / 2

    def merged(self, other: "CovarianceAccumulator") -> "CovarianceAccumulator":
        """The statistics of both accumulators' rows together (same bands, same centring)."""
        if other.total is None:
            return self
        if self.total is None:
            return other
        d = other.shift - self.shift  # re-express `other`'s sums about this accumulator's shift
        total = self.total + other.total + other.count * d
        outer = (
            self.outer
            + other.outer
            + np.outer(other.total, d)
            + np.outer(d, other.total)
            + other.count * np.outer(d, d)
        )
        return CovarianceAccumulator(self.n_bands, self.count + other.count, self.shift, total, outer, self.centred)

    def second_moment(self) -> np.ndarray:
        """E[x x'] about zero (for differences, whose mean is zero by construction)."""
        if self.count < 2 or self.total is None:
            raise FieldError(
                "mnf",
                "noise",
                f"need neighbouring same-class pixel pairs, got {self.count}",
                "give the fit larger labelled regions",
            )
        s, m = self.shift, self.total / self.count
        # sum (xs + s)(xs + s)' = outer + n s m' + n m s' + n s s'
        mom = self.outer / self.count + np.outer(s, m) + np.outer(m, s) + np.outer(s, s)
        return (mom + mom.T) / 2


def neighbour_differences(spectra: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Differences of horizontally adjacent pixels that carry the same label (>= 0) and finite
    spectra: (n_pairs, bands). `spectra` (H, W, B), `labels` (H, W) int (negative = not used)."""
    a, b = spectra[:, :-1], spectra[:, 1:]
    la, lb = labels[:, :-1], labels[:, 1:]
    ok = (la >= 0) & (la == lb)
    d = a[ok] - b[ok]
    return d[np.all(np.isfinite(d), axis=1)]


@dataclass(frozen=True)
class MNFTransform:
    """A fitted MNF: features = spectra @ matrix + offset (offset = -mean @ matrix)."""

    mean: np.ndarray  # (B,) float64, signal mean of the training pixels
    matrix: np.ndarray  # (B, k) float64, columns = components, noise-whitened (unit noise variance)
    snr: np.ndarray  # (k,) lambda - 1 of the kept components, descending
    all_snr: np.ndarray  # (B,) every component's lambda - 1, for the record
    wavelength_nm: np.ndarray  # (B,) the grid the transform was fitted on
    regularisation: float
    rule: str

    @property
    def n_bands(self) -> int:
        return int(self.matrix.shape[0])

    @property
    def n_components(self) -> int:
        return int(self.matrix.shape[1])

    @property
    def offset(self) -> np.ndarray:
        return -self.mean @ self.matrix

    def apply(self, spectra: np.ndarray) -> np.ndarray:
        """(..., B) -> (..., k) float32, one matrix multiply."""
        x = np.asarray(spectra, dtype=np.float32)
        if x.shape[-1] != self.n_bands:
            raise FieldError(
                "mnf",
                "n_bands",
                f"spectra have {x.shape[-1]} bands, the transform {self.n_bands}",
                "use a model trained on this camera's band set",
            )
        return x @ self.matrix.astype(np.float32) + self.offset.astype(np.float32)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "mean": self.mean,
            "matrix": self.matrix,
            "snr": self.snr,
            "all_snr": self.all_snr,
            "wavelength_nm": self.wavelength_nm,
            "regularisation": np.array(self.regularisation),
            "rule": np.array(self.rule),
        }

    @classmethod
    def from_arrays(cls, a, source: str = "mnf") -> "MNFTransform":
        for k in ("mean", "matrix", "snr", "all_snr", "wavelength_nm", "regularisation", "rule"):
            if k not in a:
                raise FieldError(source, k, "missing from the MNF file", "retrain the model")
        t = cls(
            np.asarray(a["mean"], np.float64),
            np.asarray(a["matrix"], np.float64),
            np.asarray(a["snr"]),
            np.asarray(a["all_snr"]),
            np.asarray(a["wavelength_nm"], np.float64),
            float(a["regularisation"]),
            str(a["rule"]),
        )
        b = t.mean.shape[0]
        if t.matrix.ndim != 2 or t.matrix.shape[0] != b or t.wavelength_nm.shape != (b,):
            raise FieldError(
                source,
                "matrix",
                f"shapes disagree: mean {t.mean.shape}, matrix {t.matrix.shape}, wavelength_nm {t.wavelength_nm.shape}",
                "retrain the model",
            )
        return t


def choose_components(
    snr: np.ndarray,
    n_components: int | float | None = None,
    min_snr: float = MIN_SNR,
    max_components: int = MAX_COMPONENTS,
    min_components: int = MIN_COMPONENTS,
) -> tuple[int, str]:
    """How many components to keep, and the rule in words. `snr` descending."""
    b = snr.size
    if n_components is None:
        k = int(np.sum(snr >= min_snr))
        k = max(min(k, max_components), min(min_components, max_components, b))
        return k, f"SNR (lambda - 1) >= {min_snr:g}, at most {max_components}, at least {min_components}"
    if isinstance(n_components, float) and 0.0 < n_components < 1.0:
        k = max(1, int(round(n_components * b)))
        return k, f"fraction {n_components:g} of {b} bands"
    k = int(n_components)
    if not 1 <= k <= b:
        raise FieldError("mnf", "n_components", f"must be in 1..{b} or a fraction in (0, 1), got {n_components}")
    return k, f"fixed {k} components"


def fit_mnf(
    signal: CovarianceAccumulator,
    noise: CovarianceAccumulator,
    wavelength_nm: np.ndarray,
    n_components: int | float | None = None,
    regularisation: float = REGULARISATION,
    min_snr: float = MIN_SNR,
    max_components: int = MAX_COMPONENTS,
) -> MNFTransform:
    """Fit MNF from accumulated signal statistics and neighbour-difference statistics.

    `noise` accumulates the raw differences x_i - x_j; the noise covariance is half their second
    moment (the differences have zero mean by construction, so it is not subtracted)."""
    mean, s_cov = signal.mean_cov()
    n_cov = noise.second_moment() / 2.0
    b = mean.size
    scale = max(float(np.trace(n_cov)) / b, np.finfo(np.float64).tiny)
    n_reg = n_cov + regularisation * scale * np.eye(b)
    # Generalised symmetric problem S v = lambda N v; eigh returns ascending and N-orthonormal vectors
    # (v' N v = 1: each component has unit noise variance).
    lam, vec = scipy.linalg.eigh(s_cov, n_reg)
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order]
    snr = lam - 1.0
    k, rule = choose_components(snr, n_components, min_snr, max_components)
    # Sign convention: the largest-magnitude loading of each component is positive (reproducible).
    v = vec[:, :k]
    signs = np.sign(v[np.argmax(np.abs(v), axis=0), np.arange(k)])
    v = v * np.where(signs == 0, 1.0, signs)
    wl = np.asarray(wavelength_nm, np.float64)
    if wl.shape != (b,):
        raise FieldError("mnf", "wavelength_nm", f"expected {b} wavelengths, got {wl.shape}")
    return MNFTransform(mean, v, snr[:k], snr, wl, regularisation, rule)


def standardised_bands(signal: CovarianceAccumulator, wavelength_nm: np.ndarray) -> MNFTransform:
    """No MNF: every band standardised to zero mean and unit variance over the training pixels, as a
    transform of the same kind (features = spectra @ diag(1 / sd) - mean / sd), so a model can be run
    on the bands as its paper did, with everything downstream unchanged. A band that never varies
    keeps a scale of 1 (its feature is then constant 0). `snr` holds each band's variance."""
    mean, cov = signal.mean_cov()
    var = np.diag(cov).copy()
    sd = np.where(var > 0, np.sqrt(np.maximum(var, 0)), 1.0)
    wl = np.asarray(wavelength_nm, np.float64)
    if wl.shape != mean.shape:
        raise FieldError("mnf", "wavelength_nm", f"expected {mean.size} wavelengths, got {wl.shape}")
    return MNFTransform(mean, np.diag(1.0 / sd), var, var, wl, 0.0, f"standardised bands (no MNF), all {mean.size}")


def fit_mnf_image(spectra: np.ndarray, labels: np.ndarray, wavelength_nm: np.ndarray, **kw) -> MNFTransform:
    """Convenience for one labelled image in memory: (H, W, B) + (H, W) labels (>= 0 used)."""
    b = spectra.shape[-1]
    sig, noi = CovarianceAccumulator(b), CovarianceAccumulator(b, centred=False)
    x = spectra[labels >= 0]
    sig.add(x[np.all(np.isfinite(x), axis=1)])
    noi.add(neighbour_differences(spectra, labels))
    return fit_mnf(sig, noi, wavelength_nm, **kw)


__all__ = [
    "MNFTransform",
    "CovarianceAccumulator",
    "fit_mnf",
    "fit_mnf_image",
    "neighbour_differences",
    "choose_components",
    "standardised_bands",
]
