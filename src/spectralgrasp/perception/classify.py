"""Cube (+ mask) -> per-pixel class probabilities, through ONNX Runtime or torch.

The work, per cube: the saved MNF (one float32 matrix multiply, `B -> k`) on the pixels to classify,
then the network on the k features (spectrum models) or on the p x p neighbourhood of features
around each pixel (patch models; features of pixels outside the mask are zero, the training mean,
as in training). Pixels are processed in row blocks, so memory stays at a few blocks beyond the
cube itself, and only pixels in the mask are touched: background and invalid pixels are never
classified and come back NaN.

Runtime: ONNX Runtime runs the exported graph (`model.onnx`); torch runs the saved weights. Both
are measured by `spectralgrasp bench --only classifier_throughput`; the default is `DEFAULT_RUNTIME`,
the faster one on the 2-core machine (see docs/perception-classifiers.md for the figures).

The `numba` runtime (the default through "auto" where the model dir allows it: `ours` with its
weights.npz) runs the MNF in ONNX Runtime and the network as a compiled loop
(`models/ours_kernel.py`), block by block like the ONNX path below; about twice as fast again.

With ONNX Runtime, spectrum models run the MNF inside the graph (`modeldir.with_mnf`: spectra in,
probabilities and features out), on small row blocks (`FUSED_ROWS`, ~4 k pixels: a block's
activations stay in the core's cache) spread over the cores by a thread pool, one single-threaded
graph run per block. On the 2-core machine that was faster than running each block with two
intra-op threads, whose per-operator fork and join costs more than these small GEMMs take.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.mnf import MNFTransform
from spectralgrasp.perception.modeldir import ModelDir, default_model_dir
from spectralgrasp.perception.types import PixelProbabilities

DEFAULT_RUNTIME = "auto"  # "numba" where the model dir allows it (ours with weights.npz), else "onnx"
RUNTIMES = ("auto", "numba", "onnx", "torch")
BLOCK_ROWS = 32
BATCH = 65536
WAVELENGTH_TOL_NM = 0.5
DENSE_FRACTION = 0.5
STREAM_ROWS = 64  # 64 x 512 px x 448 bands = 59 MB of spectra per block
FUSED_ROWS = 8  # 8 x 512 px x 448 bands = 7 MB of spectra per graph run


def _row_block(spectra: np.ndarray, mask: np.ndarray, r0: int, rows: int):
    """(block mask (h, W), block spectra, dense) of rows r0:r0 + rows, or None when no pixel of it is
    masked. `dense`: most of the block is wanted, so it goes in whole instead of gathered."""
    m = mask[r0 : r0 + rows]
    frac = m.mean()
    if frac == 0:
        return None
    return m, spectra[r0 : r0 + rows], frac > DENSE_FRACTION


def _scatter_block(
    out: np.ndarray, features_out: np.ndarray | None, r0: int, m: np.ndarray, p: np.ndarray, f: np.ndarray, dense: bool
) -> None:
    """Write one row block's probabilities `p` (and features `f`) into `out` (and `features_out`):
    for a dense block p, f cover every pixel of the block (NaN outside the mask); otherwise only the
    masked pixels, in mask order."""
    h, w = m.shape
    win = slice(r0, r0 + h)
    if dense:
        out[win] = np.where(m[..., None], p.reshape(h, w, -1), np.nan)
        if features_out is not None:
            features_out[win][m] = f.reshape(h, w, -1)[m]
    else:
        out[win][m] = p
        if features_out is not None:
            features_out[win][m] = f


def _mnf_blocks(spectra: np.ndarray, mask: np.ndarray, mnf: MNFTransform, rows: int):
    """(r0, block mask (h, W), features, dense) for each row block holding masked pixels.

    Where most of the block is wanted (`dense`) it is one GEMM on the contiguous block (no gather
    copy): features (h * W, k), 0 outside the mask (their NaN spectra must not reach a network).
    Otherwise only the masked pixels are gathered: features (n masked, k), in mask order."""
    a = mnf.matrix.astype(np.float32)
    b = mnf.offset.astype(np.float32)
    for r0 in range(0, spectra.shape[0], rows):
        block = _row_block(spectra, mask, r0, rows)
        if block is None:
            continue
        m, blk, dense = block
        f = (blk.reshape(-1, blk.shape[2]) if dense else blk[m]) @ a
        f += b
        if dense:
            f[~m.ravel()] = 0.0
        yield r0, m, f, dense


def mnf_features(spectra: np.ndarray, mask: np.ndarray, mnf: MNFTransform, rows: int = BLOCK_ROWS) -> np.ndarray:
    """float32 (H, W, k): MNF features where `mask`, 0 elsewhere (block by block)."""
    h, w, _ = spectra.shape
    out = np.zeros((h, w, mnf.n_components), np.float32)
    for r0, m, f, dense in _mnf_blocks(spectra, mask, mnf, rows):
        if dense:
            out[r0 : r0 + m.shape[0]] = f.reshape(m.shape[0], w, -1)
        else:
            out[r0 : r0 + m.shape[0]][m] = f
    return out


def patches_at(features: np.ndarray, rows: np.ndarray, cols: np.ndarray, patch_px: int) -> np.ndarray:
    """(n, k, p, p) neighbourhoods of features (H, W, k) centred on (rows, cols); zero outside."""
    r = patch_px // 2
    padded = np.pad(features, ((r, r), (r, r), (0, 0)))
    win = np.lib.stride_tricks.sliding_window_view(padded, (patch_px, patch_px), axis=(0, 1))  # (H, W, k, p, p)
    return np.ascontiguousarray(win[rows, cols])


def predict_features(
    features: np.ndarray,
    mask: np.ndarray,
    run: Callable[[np.ndarray], np.ndarray],
    n_classes: int,
    input_kind: str,
    patch_px: int = 1,
    batch: int = BATCH,
) -> np.ndarray:
    """float32 (H, W, C) probabilities where `mask`, NaN elsewhere. `run` maps a batch of inputs
    (n, k) or (n, k, p, p) to probabilities (n, C)."""
    h, w, _ = features.shape
    out = np.full((h, w, n_classes), np.nan, np.float32)
    rr, cc = np.nonzero(mask)
    if input_kind == "spectrum":
        x_all = features[rr, cc]
    for s in range(0, rr.size, batch):
        sl = slice(s, s + batch)
        x = x_all[sl] if input_kind == "spectrum" else patches_at(features, rr[sl], cc[sl], patch_px)
        out[rr[sl], cc[sl]] = run(x)
    return out


def grid_difference_nm(wavelength_nm: np.ndarray, reference_nm: np.ndarray) -> float:
    """Largest |difference| between two wavelength grids, band by band; inf when the band counts differ."""
    wl, ref = np.asarray(wavelength_nm, np.float64), np.asarray(reference_nm, np.float64)
    return float(np.max(np.abs(wl - ref))) if wl.shape == ref.shape and wl.size else float("inf")


def _finite_only(p: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, int]:
    """(the mask without the pixels whose probabilities are not finite, how many those were), and those
    pixels' probabilities set to NaN: a NaN in a spectrum must not become a class through an argmax."""
    bad = m & ~np.isfinite(p).all(axis=2)
    n = int(bad.sum())
    if n:
        p[bad] = np.nan
        return m & ~bad, n
    return m, 0


class Classifier:
    """A trained model dir ready to classify cubes; implements perception.types.PixelClassifier."""

    def __init__(self, model_dir: ModelDir, runtime: str = DEFAULT_RUNTIME, threads: int | None = None):

        self.model_dir: ModelDir = model_dir
        self.labels: tuple[str, ...] = tuple(model_dir.labels)
        self.mnf = model_dir.mnf
        self.input_kind = model_dir.config["input"]
        self.patch_px = int(model_dir.config.get("patch_px", 1))
        if runtime not in RUNTIMES:
            raise FieldError("classify", "runtime", f"unknown runtime {runtime!r}", f"choose one of {list(RUNTIMES)}")
        kernel = model_dir.kernel_spectra_runner() if runtime in ("auto", "numba") else None
        if runtime == "numba" and kernel is None:
            raise FieldError(
                str(model_dir.path),
                "runtime",
                "the numba runtime needs an `ours` model dir with weights.npz (two blocks of kernel 3)",
                "use --runtime onnx, or retrain to get weights.npz",
            )
        self.runtime = "numba" if kernel is not None else ("onnx" if runtime == "auto" else runtime)
        self._run = model_dir.torch_runner(threads) if self.runtime == "torch" else model_dir.onnx_runner(threads)
        self._run_spectra = None  # spectra -> (probabilities, features) per block (spectrum models, not torch)
        if kernel is not None:
            self._run_spectra = kernel
        elif self.runtime == "onnx" and self.input_kind == "spectrum":
            self._run_spectra = model_dir.onnx_spectra_runner(threads=1)
        self._workers = max(1, threads or os.cpu_count() or 1)
        self._pool: ThreadPoolExecutor | None = None
        self.object_model = model_dir.object_model  # None: objects average their pixels' probabilities

    def check_cube(self, n_bands: int, wavelength_nm: np.ndarray | None, source: str = "cube") -> None:
        if n_bands != self.mnf.n_bands:
            raise FieldError(
                source,
                "n_bands",
                f"the cube has {n_bands} bands, model {self.model_dir.path} expects {self.mnf.n_bands}",
                "classify cubes of the camera the model was trained on, or retrain",
            )
        if wavelength_nm is not None:
            d = grid_difference_nm(wavelength_nm, self.mnf.wavelength_nm)
            if d > WAVELENGTH_TOL_NM:
                raise FieldError(
                    source,
                    "wavelength_nm",
                    f"the cube's wavelength grid differs from the model's "
                    f"(max difference {d if np.isfinite(d) else None} nm, tolerance "
                    f"{WAVELENGTH_TOL_NM} nm)",
                    "resample the cube to the model's grid or retrain",
                )

    def predict_array(
        self, spectra: np.ndarray, mask: np.ndarray, rows: int = STREAM_ROWS, features_out: np.ndarray | None = None
    ) -> np.ndarray:
        """float32 (H, W, C) probabilities where `mask`, NaN elsewhere. `features_out` (H, W, k),
        if given, receives the MNF features where `mask` (left as it is elsewhere)."""
        if self.input_kind != "spectrum":  # patch models need every pixel's features first
            feats = mnf_features(spectra, mask, self.mnf)
            if features_out is not None:
                features_out[mask] = feats[mask]
            return predict_features(feats, mask, self._run, len(self.labels), self.input_kind, self.patch_px)
        if self._run_spectra is not None:
            return self._predict_fused(spectra, mask, features_out)
        # Spectrum models: MNF and network block by block, so each block's spectra, features and
        # activations stay in cache; dense blocks skip the gather and scatter copies.
        h, w, _ = spectra.shape
        out = np.full((h, w, len(self.labels)), np.nan, np.float32)
        for r0, m, f, dense in _mnf_blocks(spectra, mask, self.mnf, rows):
            _scatter_block(out, features_out, r0, m, self._run(f), f, dense)
        return out

    def _predict_fused(
        self, spectra: np.ndarray, mask: np.ndarray, features_out: np.ndarray | None, rows: int = FUSED_ROWS
    ) -> np.ndarray:
        """predict_array through the one-graph runner, row blocks spread over the thread pool.
        Dense blocks go in whole (no gather copy): their invalid pixels' NaN spectra give NaN rows,
        pixel by pixel, which are replaced by NaN anyway; features_out is written only in `mask`."""
        h, w, b = spectra.shape
        out = np.full((h, w, len(self.labels)), np.nan, np.float32)

        def block(r0: int) -> None:
            blk = _row_block(spectra, mask, r0, rows)
            if blk is None:
                return
            m, x, dense = blk
            p, f = self._run_spectra(x.reshape(-1, b) if dense else x[m])
            _scatter_block(out, features_out, r0, m, p, f, dense)

        starts = range(0, h, rows)
        if self._workers == 1:
            for r0 in starts:
                block(r0)
        else:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self._workers, thread_name_prefix="classify")
            for _ in self._pool.map(block, starts):  # re-raises a block's error here
                pass
        return out

    def predict_proba(self, cube, mask: np.ndarray | None = None) -> PixelProbabilities:
        self.check_cube(cube.reflectance.shape[2], cube.wavelength_nm)
        m = cube.valid.copy()
        if mask is not None:
            mask = np.asarray(mask, bool)
            if mask.shape != m.shape:
                raise FieldError("classify", "mask", f"shape {mask.shape} differs from the cube's {m.shape}")
            m &= mask
        om = self.object_model
        # an object model on MNF features needs them kept; one on the log reflectance averages the cube itself
        on_cube = om is not None and om.input == "log_reflectance"
        feats = np.zeros(m.shape + (self.mnf.n_components,), np.float32) if om is not None and not on_cube else None
        p = self.predict_array(cube.reflectance, m, features_out=feats)
        m, dropped = _finite_only(p, m)
        return PixelProbabilities(
            p,
            m,
            self.labels,
            features=feats,
            object_model=om,
            spectra=cube.reflectance if on_cube else None,
            dropped_px=dropped,
        )


def load_classifier(
    model_dir: Path | ModelDir | None = None,
    runtime: str = DEFAULT_RUNTIME,
    threads: int | None = None,
    n_bands: int | None = None,
) -> Classifier:
    """The classifier of `model_dir` (a model folder, or one already loaded), or when None the shipped
    default textile model: the full sensor's (448 bands), or the one for `n_bands`-band cubes (e.g. 24:
    the quick sensor)."""
    if isinstance(model_dir, ModelDir):
        return Classifier(model_dir, runtime, threads)
    return Classifier(ModelDir.load(default_model_dir(n_bands) if model_dir is None else model_dir), runtime, threads)


__all__ = ["Classifier", "load_classifier", "mnf_features", "patches_at", "predict_features", "DEFAULT_RUNTIME"]
