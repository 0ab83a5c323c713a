"""Pictures of a cube and its labels: pseudo-RGB, RGB render, ground-truth overlay, class spectra.

`make_pictures(path, out)` (the CLI's `spectralgrasp pictures`) takes a dataset scene folder
(cube.h5 + labels.h5 [+ rgb.png]) or a cube file (labels are used when `labels.h5` or
`<stem>_labels.h5` lies beside it) and writes PNGs named `<name>_<kind>.png`:

* `pseudo_rgb` - cubefile.pseudo_rgb (640/550/460 nm, min-max per channel, gamma 1/2.2).
* `rgb` - the scene's RGB camera render if the folder has one, else the cube's reflectance seen by
  the CIE observer under a halogen lamp (world/rgb_camera.spectra_to_srgb, noise-free).
* `ground_truth` - the class map over a dimmed pseudo-RGB, piece outlines, legend.
* `spectra` - mean +- one standard deviation of every class's pixels (valid pixels, one pixel
  inside each piece's visible region so that mixed edge pixels do not widen the bands), like the
  paper's spectra figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.util_io import atomic_path


def _inputs(path: Path) -> tuple[Path, Path | None, Path | None, str]:
    """(cube file, labels file or None, rgb png or None, name)."""
    if path.is_dir():
        cube = path / "cube.h5"
        if not cube.exists():
            raise FieldError(
                str(path), "cube.h5", "no cube in this folder", "give a dataset scene folder or a cube file"
            )
        labels = path / "labels.h5"
        rgb = path / "rgb.png"
        return cube, labels if labels.exists() else None, rgb if rgb.exists() else None, path.name
    if not path.exists():
        raise FieldError(str(path), "(file)", "does not exist")
    for cand in (path.parent / f"{path.stem}_labels.h5", path.parent / "labels.h5"):
        if cand.exists() and cand != path:
            rgb = path.parent / f"{path.stem}_rgb.png"
            return path, cand, rgb if rgb.exists() else None, path.stem
    return path, None, None, path.stem


def _save_figure(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")


def _cube_rgb(cube) -> np.ndarray:
    """Noise-free sRGB of the cube's reflectance under a 3000 K halogen lamp."""
    from spectralgrasp.world.rgb_camera import halogen_spectrum, spectra_to_srgb

    wl = cube.wavelength_nm
    vis = (wl >= 360.0) & (wl <= 830.0)
    if vis.sum() < 2:
        raise FieldError("make_pictures", "wavelength_nm", "the cube has no visible bands for an RGB render")
    r = np.nan_to_num(cube.reflectance[:, :, vis], nan=0.0)
    srgb = spectra_to_srgb(r, wl[vis], halogen_spectrum(wl[vis], 3000.0))
    srgb[~cube.valid] = 0.0
    return np.round(srgb * 255.0).astype(np.uint8)


def _extent(cube) -> list[float]:
    dy, dx = cube.pixel_mm
    return [cube.x_mm[0] - dx / 2, cube.x_mm[-1] + dx / 2, cube.y_mm[-1] + dy / 2, cube.y_mm[0] - dy / 2]


def _image_figure(img: np.ndarray, cube, title: str):
    import matplotlib.pyplot as plt

    h, w = img.shape[:2]
    fig, ax = plt.subplots(figsize=(5.0, 5.0 * h / w + 0.6))
    ax.imshow(img, extent=_extent(cube), interpolation="nearest")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    return fig


def _class_colours(classes: list[int]):
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return {c: cmap(i % 20) for i, c in enumerate(classes)}


def make_pictures(path: Path, out: Path) -> list[Path]:
    """Write the PNGs described in the module docstring; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from PIL import Image

    from spectralgrasp.cube.cubefile import pseudo_rgb, read_cube, save_png
    from spectralgrasp.datasets.make import read_labels

    path, out = Path(path), Path(out)
    cube_path, labels_path, rgb_path, name = _inputs(path)
    cube = read_cube(cube_path)
    written: list[Path] = []

    prgb = pseudo_rgb(cube)
    p = out / f"{name}_pseudo_rgb.png"
    save_png(p, prgb)
    written.append(p)

    p = out / f"{name}_rgb.png"
    if rgb_path is not None:
        rgb = np.asarray(Image.open(rgb_path).convert("RGB"))
    else:
        rgb = _cube_rgb(cube)
    save_png(p, rgb)
    written.append(p)

    if labels_path is None:
        return written
    lab = read_labels(labels_path)
    if lab.class_id.shape != cube.valid.shape:
        raise FieldError(
            str(labels_path),
            "class_id",
            f"shape {lab.class_id.shape} differs from the cube's {cube.valid.shape}",
            "use the labels made with this cube",
        )
    names = lab.class_names
    classes = sorted(int(c) for c in np.unique(lab.class_id) if c >= 0)
    colours = _class_colours(classes)

    # ground-truth overlay
    base = prgb.astype(np.float64) / 255.0 * 0.45
    over = base.copy()
    for c in classes:
        m = lab.class_id == c
        over[m] = 0.35 * base[m] + 0.65 * np.array(colours[c][:3])
    inst = lab.instance_id
    # Piece outlines: pixels of a piece with a 4-neighbour of another piece or the table; only on
    # pictures wide enough that a one-pixel line does not swamp the pieces.
    diff = np.zeros(inst.shape, dtype=bool)
    diff[:-1] |= inst[:-1] != inst[1:]
    diff[1:] |= inst[:-1] != inst[1:]
    diff[:, :-1] |= inst[:, :-1] != inst[:, 1:]
    diff[:, 1:] |= inst[:, :-1] != inst[:, 1:]
    edge = diff & (inst >= 0) if inst.shape[1] >= 256 else np.zeros(inst.shape, dtype=bool)
    over[edge] = 1.0
    flap = lab.back_side & ~edge
    over[flap] = over[flap] * 0.75  # folded flaps (back face up) a little darker
    fig = _image_figure((over * 255).astype(np.uint8), cube, f"{name}: ground truth (top-most piece)")
    handles = [Patch(color=colours[c], label=names[c] if c < len(names) else str(c)) for c in classes]
    fig.axes[0].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, frameon=False)
    p = out / f"{name}_ground_truth.png"
    _save_figure(fig, p)
    plt.close(fig)
    written.append(p)

    # class spectra, mean +- std over interior pixels
    from scipy.ndimage import binary_erosion

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    wl = cube.wavelength_nm
    for c in classes:
        m = np.zeros(inst.shape, dtype=bool)
        for i in np.unique(inst[lab.class_id == c]):
            m |= binary_erosion(inst == i, iterations=1)
        m &= cube.valid
        if not m.any():
            continue
        x = cube.reflectance[m].astype(np.float64)
        mu, sd = np.nanmean(x, axis=0), np.nanstd(x, axis=0)
        col = colours[c]
        label = names[c] if c < len(names) else str(c)
        ax.plot(wl, mu, color=col, lw=1.4, label=f"{label} ({m.sum()} px)")
        ax.fill_between(wl, mu - sd, mu + sd, color=col, alpha=0.25, lw=0)
    ax.set_xlabel("wavelength (nm)")
    ax.set_ylabel("reflectance")
    ax.set_title(f"{name}: class spectra, mean ± 1 std")
    ax.set_xlim(wl[0], wl[-1])
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    p = out / f"{name}_spectra.png"
    _save_figure(fig, p)
    plt.close(fig)
    written.append(p)
    return written


__all__ = ["make_pictures"]
