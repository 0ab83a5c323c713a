"""Figures of the material library: `uv run python -m spectralgrasp.world.figures docs/figures`."""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from spectralgrasp.util_io import atomic_path  # noqa: E402
from spectralgrasp.world import materials as mat  # noqa: E402

BLACKS = ("linen", "wool", "silk", "acetate")
_COLOURS = {"linen": "tab:orange", "wool": "tab:red", "silk": "tab:purple", "acetate": "tab:green"}
_DYE_COLOURS = {"black": "k", "white": "0.55", "blue": "tab:blue", "yellow": "gold"}
# feature positions from docs/reference-data.md, labelled on the plots
_BANDS_NM = (
    (730, "H2O"),
    (920, "C-H"),
    (970, "H2O"),
    (1200, "C-H + H2O"),
    (1450, "H2O"),
    (1490, "O-H cell."),
    (1515, "N-H"),
    (1660, "PET/C-H"),
)


def plot_spectra(out_dir: str | Path, n_samples: int = 40, seed: int = 0) -> list[Path]:
    """Write spectra_black.png (mean +- std of the four blacks, VNIR and SWIR) and spectra_all.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    wl = mat.WAVELENGTH_NM
    rng = np.random.default_rng(seed)

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    for fibre in BLACKS:
        s = np.stack(
            [mat.reflectance(fibre, "black", wl, mat.sample_variation(rng, "realistic")) for _ in range(n_samples)]
        )
        mean, std = s.mean(0), s.std(0)
        for ax in axes:
            ax.plot(wl, mean, color=_COLOURS[fibre], label=f"{fibre} ({mat.dye_class_of(fibre)[0]})")
            ax.fill_between(wl, mean - std, mean + std, color=_COLOURS[fibre], alpha=0.2, lw=0)
    panels = (((400, 1000), "VNIR (FX10 class)"), ((900, 1700), "SWIR (FX17 class)"))
    for ax, ((lo, hi), title) in zip(axes, panels):
        ax.set_xlim(lo, hi)
        ax.set_ylim(0, 1)
        ax.set_title(f"black textiles, {title}")
        ax.set_xlabel("wavelength (nm)")
        ax.grid(alpha=0.3)
        for b, name in _BANDS_NM:
            if lo < b < hi:
                ax.axvline(b, color="0.7", lw=0.8, ls=":")
                ax.text(b, 0.97, name, rotation=90, fontsize=7, va="top", ha="right", color="0.4")
    axes[0].set_ylabel("reflectance factor")
    axes[0].legend(loc="center left", fontsize=8)
    fig.suptitle(
        f"mean ± std over {n_samples} samples per fibre, sample_variation(rng, 'realistic'), seed {seed}", fontsize=10
    )
    p_black = out / "spectra_black.png"
    with atomic_path(p_black) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(3, 3, figsize=(13, 10), sharex=True, sharey=True, constrained_layout=True)
    for ax, fibre in zip(axes.flat, mat.FIBRES):
        for dye in mat.DYES:
            ax.plot(wl, mat.reflectance(fibre, dye, wl), color=_DYE_COLOURS[dye], label=dye)
        ax.set_title(f"{fibre} ({'/'.join(mat.dye_class_of(fibre))})", fontsize=10)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("wavelength (nm)")
    for ax in axes[:, 0]:
        ax.set_ylabel("reflectance factor")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("nominal samples of every fibre x dye (SampleVariation())")
    p_all = out / "spectra_all.png"
    with atomic_path(p_all) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return [p_black, p_all]


if __name__ == "__main__":
    for p in plot_spectra(sys.argv[1] if len(sys.argv) > 1 else "docs/figures"):
        print(p)
