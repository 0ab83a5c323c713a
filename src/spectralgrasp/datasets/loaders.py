"""Labelled cubes a user brings: MATLAB .mat benchmark files, ENVI cube + classification image,
and this project's own dataset scenes.

* MATLAB (`load_mat`): the layout of the public Indian Pines / Pavia / Salinas files - one variable
  holding the cube (H, W, B) and one holding the ground truth (H, W) integer map, 0 = unlabelled;
  often in two files (`Indian_pines_corrected.mat` + `Indian_pines_gt.mat`). Keys are found by
  their common names, else by shape (one 3-D numeric array, one 2-D integer map of the same H x W),
  or named explicitly. v5/v7 files are read with scipy.io.loadmat, v7.3 (HDF5) with h5py.
* ENVI (`load_envi`): a cube header (.hdr) + data file through Spectral Python, labels from an ENVI
  classification image (class names from its header) or a given array.
* Our own (`load_scene`): a dataset scene folder (cube.h5 + labels.h5, datasets/make.py).

Every failure is a typed error naming the key or field and the fix: FieldError for labels and
keys, CubeFormatError for the cube.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.cube.cubefile import require_image_axes
from spectralgrasp.errors import CubeFormatError, FieldError

# Class names of the public benchmark scenes, index = label value (0 = unlabelled). Source: the
# scenes' distribution page, Grupo de Inteligencia Computacional (UPV/EHU), "Hyperspectral Remote
# Sensing Scenes" (names recalled from that page's tables).
INDIAN_PINES = (
    "Unlabelled",
    "Alfalfa",
    "Corn-notill",
    "Corn-mintill",
    "Corn",
    "Grass-pasture",
    "Grass-trees",
    "Grass-pasture-mowed",
    "Hay-windrowed",
    "Oats",
    "Soybean-notill",
    "Soybean-mintill",
    "Soybean-clean",
    "Wheat",
    "Woods",
    "Buildings-Grass-Trees-Drives",
    "Stone-Steel-Towers",
)
SALINAS = (
    "Unlabelled",
    "Brocoli_green_weeds_1",
    "Brocoli_green_weeds_2",
    "Fallow",
    "Fallow_rough_plow",
    "Fallow_smooth",
    "Stubble",
    "Celery",
    "Grapes_untrained",
    "Soil_vinyard_develop",
    "Corn_senesced_green_weeds",
    "Lettuce_romaine_4wk",
    "Lettuce_romaine_5wk",
    "Lettuce_romaine_6wk",
    "Lettuce_romaine_7wk",
    "Vinyard_untrained",
    "Vinyard_vertical_trellis",
)
PAVIA_UNIVERSITY = (
    "Unlabelled",
    "Asphalt",
    "Meadows",
    "Gravel",
    "Trees",
    "Painted metal sheets",
    "Bare Soil",
    "Bitumen",
    "Self-Blocking Bricks",
    "Shadows",
)
PAVIA_CENTRE = (
    "Unlabelled",
    "Water",
    "Trees",
    "Asphalt",
    "Self-Blocking Bricks",
    "Bitumen",
    "Tiles",
    "Shadows",
    "Meadows",
    "Bare Soil",
)

# cube key (lower case) -> (ground-truth key, class names)
KNOWN_MAT_KEYS: dict[str, tuple[str, tuple[str, ...] | None]] = {
    "indian_pines_corrected": ("indian_pines_gt", INDIAN_PINES),
    "indian_pines": ("indian_pines_gt", INDIAN_PINES),
    "paviau": ("paviau_gt", PAVIA_UNIVERSITY),
    "pavia": ("pavia_gt", PAVIA_CENTRE),
    "salinas_corrected": ("salinas_gt", SALINAS),
    "salinas": ("salinas_gt", SALINAS),
    "salinasa_corrected": ("salinasa_gt", None),
    "salinasa": ("salinasa_gt", None),
    "ksc": ("ksc_gt", None),
    "botswana": ("botswana_gt", None),
}
_WAVELENGTH_KEYS = ("wavelength_nm", "wavelength", "wavelengths", "wl", "lambda")


@dataclass
class LabeledCube:
    """A cube with a per-pixel label map."""

    cube: np.ndarray  # float32 (H, W, B)
    labels: np.ndarray  # int32 (H, W)
    wavelength_nm: np.ndarray | None = None  # (B,) if known
    class_names: tuple[str, ...] | None = None  # index = label value, if known
    background: int | None = 0  # label value meaning "unlabelled" (benchmark files: 0; ours: -1)
    source: str = ""
    cube_key: str | None = None
    labels_key: str | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        h, w, b = self.cube.shape
        return h, w, b

    def labelled(self) -> np.ndarray:
        """bool (H, W): pixels that carry a class."""
        ok = self.labels >= 0
        if self.background is not None:
            ok &= self.labels != self.background
        return ok


# --- checks shared by the readers ----------------------------------------------------------------


def _as_cube(arr: Any, source: str, key: str) -> np.ndarray:
    a = np.asarray(arr)
    if a.ndim != 3:
        raise CubeFormatError(
            source,
            key,
            f"expected a 3-D cube (H, W, bands), got shape {a.shape}",
            "name the cube variable with cube_key=",
        )
    if a.dtype.kind not in "iuf":
        raise CubeFormatError(
            source,
            key,
            f"wrong dtype {a.dtype}: a cube must hold real numbers",
            "store the cube as an integer or floating-point array",
        )
    out = a.astype(np.float32, copy=False)
    if np.isinf(out).any():
        raise CubeFormatError(source, key, "contains infinite values", "mark bad pixels as NaN")
    return out


def _as_labels(arr: Any, source: str, key: str, hw: tuple[int, int]) -> np.ndarray:
    a = np.asarray(arr)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        raise FieldError(
            source,
            key,
            f"expected a 2-D label map (H, W), got shape {a.shape}",
            "name the ground-truth variable with labels_key=",
        )
    if a.shape != hw:
        raise FieldError(
            source,
            key,
            f"label map is {a.shape[0]} x {a.shape[1]} but the cube is {hw[0]} x {hw[1]}",
            "use the ground truth that belongs to this cube (or crop both alike)",
        )
    if a.dtype.kind in "iu":
        return a.astype(np.int32)
    if a.dtype.kind == "b":
        return a.astype(np.int32)
    if a.dtype.kind == "f":
        if not np.isfinite(a).all():
            raise FieldError(source, key, "label map contains NaN or infinite values", "store class numbers only")
        if np.any(a != np.round(a)):
            raise FieldError(
                source,
                key,
                f"wrong dtype {a.dtype}: label values are not whole numbers",
                "a ground truth holds integer class numbers; is this the cube?",
            )
        return a.astype(np.int32)
    raise FieldError(source, key, f"wrong dtype {a.dtype} for a label map", "store integer class numbers")


def _wavelengths(values: Any, n_bands: int, source: str, key: str, units: str | None = None) -> np.ndarray:
    try:
        wl = np.asarray(values, dtype=np.float64).ravel()
    except (TypeError, ValueError) as e:
        raise FieldError(source, key, f"wavelengths are not numeric ({e})") from e
    if wl.size != n_bands:
        raise FieldError(source, key, f"{wl.size} wavelengths for {n_bands} bands", "give one wavelength per band")
    u = (units or "").lower()
    if u.startswith("micro") or u in ("um", "µm") or (not u and wl.max() < 30.0):
        wl = wl * 1000.0  # micrometres (ENVI often) -> nm
    return wl


# --- MATLAB ------------------------------------------------------------------------------------


def _read_mat(path: Path) -> dict[str, np.ndarray]:
    """Variables of a .mat file (v5/v7 via scipy, v7.3 via h5py), in MATLAB's (row, col, ...) order."""
    import h5py

    src = str(path)
    if not path.exists():
        raise FieldError(src, "(file)", "does not exist")
    if h5py.is_hdf5(src):
        out: dict[str, np.ndarray] = {}
        with h5py.File(src, "r") as h5:
            for k, obj in h5.items():
                if isinstance(obj, h5py.Dataset) and not k.startswith("#"):
                    # MATLAB writes column-major: HDF5 sees the axes reversed.
                    out[k] = np.asarray(obj[()]).T
        return out
    import scipy.io

    try:
        mat = scipy.io.loadmat(src)
    except NotImplementedError as e:  # v7.3 without an HDF5 signature we could see
        raise FieldError(src, "(file)", f"unsupported MAT version ({e})", "re-save with -v7 or -v7.3") from e
    except (ValueError, OSError, TypeError, scipy.io.matlab.MatReadError) as e:
        raise FieldError(src, "(file)", f"not a readable MATLAB file ({e})", "check the file is a complete .mat") from e
    return {k: v for k, v in mat.items() if not k.startswith("__")}


def _pick(
    variables: dict[str, np.ndarray],
    wanted: str | None,
    fallback_names: tuple[str, ...],
    test,
    what: str,
    source: str,
    key_arg: str,
) -> str:
    """Key of the variable to use: given, else a known name, else the only one passing `test`."""
    lower = {k.lower(): k for k in variables}
    if wanted is not None:
        if wanted in variables:
            return wanted
        if wanted.lower() in lower:
            return lower[wanted.lower()]
        raise FieldError(
            source,
            wanted,
            f"no variable named {wanted!r}; the file has {sorted(variables)}",
            f"pass one of those as {key_arg}=",
        )
    for name in fallback_names:
        if name in lower:
            return lower[name]
    candidates = [k for k, v in variables.items() if test(v)]
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise FieldError(source, key_arg, f"no {what} found among {sorted(variables)}", f"name it with {key_arg}=")
    raise FieldError(
        source,
        key_arg,
        f"ambiguous: several variables could be the {what}: {sorted(candidates)}",
        f"name one with {key_arg}=",
    )


def _is_cube(v: np.ndarray) -> bool:
    return isinstance(v, np.ndarray) and v.ndim == 3 and v.dtype.kind in "iuf" and min(v.shape) > 1


def _is_label_map(v: np.ndarray, hw: tuple[int, int] | None) -> bool:
    if not isinstance(v, np.ndarray) or v.ndim != 2 or (hw is not None and v.shape != hw):
        return False
    if v.dtype.kind in "iub":
        return True
    return v.dtype.kind == "f" and bool(np.isfinite(v).all() and np.all(v == np.round(v)))


def _sibling_gt(path: Path) -> list[Path]:
    """Where the public files keep the ground truth: X_corrected.mat -> X_gt.mat, X.mat -> X_gt.mat."""
    stem = path.stem
    names = [f"{stem}_gt{path.suffix}"]
    if stem.lower().endswith("_corrected"):
        names.insert(0, f"{stem[: -len('_corrected')]}_gt{path.suffix}")
    out = []
    for n in names:
        for cand in path.parent.iterdir() if path.parent.exists() else []:
            if cand.name.lower() == n.lower() and cand not in out:
                out.append(cand)
    return out


def load_mat(
    path: str | os.PathLike,
    labels_path: str | os.PathLike | None = None,
    cube_key: str | None = None,
    labels_key: str | None = None,
) -> LabeledCube:
    """Cube + ground truth from MATLAB file(s) in the public benchmark layout.

    The ground truth is looked for in `labels_path`, else in the cube's own file, else in a sibling
    file named like the public ones (`X_corrected.mat` / `X.mat` -> `X_gt.mat`).
    """
    path = Path(path)
    src = str(path)
    variables = _read_mat(path)
    ck = _pick(variables, cube_key, tuple(KNOWN_MAT_KEYS), _is_cube, "cube (3-D numeric array)", src, "cube_key")
    cube = _as_cube(variables[ck], src, ck)
    hw = cube.shape[:2]
    known_gt, names = KNOWN_MAT_KEYS.get(ck.lower(), (f"{ck.lower()}_gt", None))
    # where to look for the labels
    sources: list[tuple[Path, dict[str, np.ndarray]]] = []
    if labels_path is not None:
        lp = Path(labels_path)
        sources.append((lp, _read_mat(lp)))
    else:
        own = {k: v for k, v in variables.items() if k != ck}
        sources.append((path, own))
        for sib in _sibling_gt(path):
            sources.append((sib, _read_mat(sib)))
    last_error: FieldError | None = None
    for lp, lvars in sources:
        if not lvars:
            continue
        try:
            lk = _pick(
                lvars,
                labels_key,
                (known_gt, f"{ck.lower()}_gt"),
                lambda v: _is_label_map(v, hw),
                f"ground truth (2-D integer map of {hw[0]} x {hw[1]})",
                str(lp),
                "labels_key",
            )
        except FieldError as e:
            # An explicit labels file that fails, or an ambiguity, is an answer; otherwise look on.
            if labels_path is not None or "ambiguous" in e.problem:
                raise _explain_shape(e, lvars, hw) from None
            last_error = e
            continue
        labels = _as_labels(lvars[lk], str(lp), lk, hw)
        return LabeledCube(
            cube,
            labels,
            _mat_wavelengths(variables, cube.shape[2], src),
            names,
            0,
            src if lp == path else f"{src} + {lp}",
            ck,
            lk,
        )
    if last_error is not None:
        seen: dict[str, np.ndarray] = {}
        for _, lvars in sources:
            seen.update(lvars)
        raise _explain_shape(last_error, seen, hw)
    raise FieldError(
        src,
        "labels_key",
        f"no ground truth found: the file holds only the cube and no sibling {path.stem}_gt{path.suffix} exists",
        "pass labels_path= (the *_gt.mat file)",
    )


def _explain_shape(e: FieldError, variables: dict[str, np.ndarray], hw: tuple[int, int]) -> FieldError:
    """A missing label map often is one of the wrong size: say so."""
    if "no ground truth" not in e.problem and "no variable named" not in e.problem:
        return e
    two_d = {k: v.shape for k, v in variables.items() if isinstance(v, np.ndarray) and v.ndim == 2 and min(v.shape) > 1}
    wrong = {k: s for k, s in two_d.items() if s != hw}
    if wrong and "no ground truth" in e.problem:
        return FieldError(
            e.source,
            next(iter(wrong)),
            f"shape mismatch: 2-D maps {wrong} do not match the cube's {hw[0]} x {hw[1]}",
            "use the ground truth that belongs to this cube",
        )
    return e


def _mat_wavelengths(variables: dict[str, np.ndarray], n_bands: int, src: str) -> np.ndarray | None:
    lower = {k.lower(): k for k in variables}
    for name in _WAVELENGTH_KEYS:
        if name in lower:
            v = np.asarray(variables[lower[name]])
            if v.size == n_bands:
                return _wavelengths(v, n_bands, src, lower[name])
    return None


# --- ENVI --------------------------------------------------------------------------------------

_ENVI_DTYPES = {
    1: np.uint8,
    2: np.int16,
    3: np.int32,
    4: np.float32,
    5: np.float64,
    12: np.uint16,
    13: np.uint32,
    14: np.int64,
    15: np.uint64,
}


def _open_envi(hdr: Path, what: str):
    """spectral.io.envi image of `hdr`, after checking the data file is complete."""
    import spectral.io.envi as envi

    src = str(hdr)
    if not hdr.exists():
        raise CubeFormatError(src, "(file)", f"{what} header does not exist")
    try:
        meta = envi.read_envi_header(src)
    except Exception as e:  # spectral raises its own and plain errors for bad headers
        raise CubeFormatError(src, "(header)", f"not a readable ENVI header ({type(e).__name__}: {e})") from e
    for k in ("samples", "lines", "bands", "data type"):
        if k not in meta:
            raise CubeFormatError(src, k, "missing in the ENVI header", "add it (see the ENVI header format)")
    try:
        dtype = _ENVI_DTYPES[int(meta["data type"])]
    except (KeyError, ValueError, TypeError):
        raise CubeFormatError(
            src,
            "data type",
            f"unsupported ENVI data type {meta['data type']!r}",
            "use a real numeric type (1-5, 12-15)",
        ) from None
    try:
        img = envi.open(src)
    except Exception as e:
        raise CubeFormatError(
            src,
            "(data file)",
            f"cannot open the data file ({type(e).__name__}: {e})",
            "put the data file beside the header, named like it (.img, .dat, .raw or no suffix)",
        ) from e
    data_file = Path(img.filename)
    try:
        expected = (
            int(meta.get("header offset", 0))
            + int(meta["samples"]) * int(meta["lines"]) * int(meta["bands"]) * np.dtype(dtype).itemsize
        )
    except (TypeError, ValueError):
        raise CubeFormatError(
            src, "samples/lines/bands", "not integers in the header", "write them as plain integers, e.g. samples = 512"
        ) from None
    require_image_axes(meta, src)
    size = data_file.stat().st_size
    if size < expected:
        raise CubeFormatError(
            str(data_file),
            "(data file)",
            f"truncated: {size} bytes, the header needs {expected}",
            "copy the complete data file (or fix samples/lines/bands in the header)",
        )
    return img, meta


def load_envi(
    hdr_path: str | os.PathLike,
    labels_hdr: str | os.PathLike | None = None,
    labels: np.ndarray | None = None,
    background: int | None = 0,
) -> LabeledCube:
    """ENVI cube + labels (an ENVI classification image, or an array)."""
    hdr = Path(hdr_path)
    img, meta = _open_envi(hdr, "cube")
    src = str(hdr)
    cube = _as_cube(np.asarray(img.load()), src, "(data file)")
    wl = None
    if "wavelength" in meta:
        wl = _wavelengths(meta["wavelength"], cube.shape[2], src, "wavelength", meta.get("wavelength units"))
    names: tuple[str, ...] | None = None
    if labels_hdr is not None:
        lh = Path(labels_hdr)
        limg, lmeta = _open_envi(lh, "classification image")
        if int(lmeta["bands"]) != 1:
            raise FieldError(str(lh), "bands", f"a classification image has 1 band, got {lmeta['bands']}")
        labels = np.asarray(limg.load())[:, :, 0]
        if "class names" in lmeta:
            names = tuple(str(n).strip() for n in lmeta["class names"])
        lab = _as_labels(labels, str(lh), "(data file)", cube.shape[:2])
        source = f"{src} + {lh}"
        if names is not None and lab.size and lab.max() >= len(names):
            raise FieldError(
                str(lh),
                "class names",
                f"{len(names)} names but labels go up to {lab.max()}",
                "list one name per class value in the header",
            )
    elif labels is not None:
        lab = _as_labels(labels, "labels", "labels", cube.shape[:2])
        source = src
    else:
        raise FieldError(
            src, "labels_hdr", "no labels given", "pass labels_hdr= (ENVI classification image) or labels="
        )
    return LabeledCube(cube, lab, wl, names, background, source)


# --- a cube without labels, to classify -------------------------------------------------------------


@dataclass(frozen=True)
class ImageCube:
    """A cube to classify, in the shape the classifiers read (`reflectance`, `valid`, `wavelength_nm`)."""

    reflectance: np.ndarray  # float32 (H, W, B)
    valid: np.ndarray  # bool (H, W): every band finite
    wavelength_nm: np.ndarray | None
    source: str
    x_mm: None = None  # no metric grid: pixels are indices (a corrected cube .h5 has one)
    y_mm: None = None


def read_image_cube(path: str | os.PathLike, cube_key: str | None = None) -> ImageCube:
    """An ENVI cube (.hdr), the cube of a .mat file (its key found as by `load_mat`) or a .npy
    (H, W, B) array, for `classify` / `perceive` on data that is not a corrected cube (.h5)."""
    p = Path(path)
    src, wl = str(p), None
    suffix = p.suffix.lower()
    if suffix == ".hdr":
        img, meta = _open_envi(p, "cube")
        cube = _as_cube(np.asarray(img.load()), src, "(data file)")
        if "wavelength" in meta:
            wl = _wavelengths(meta["wavelength"], cube.shape[2], src, "wavelength", meta.get("wavelength units"))
    elif suffix == ".mat":
        variables = _read_mat(p)
        key = _pick(variables, cube_key, tuple(KNOWN_MAT_KEYS), _is_cube, "cube (a 3-D array)", src, "cube_key")
        cube = _as_cube(variables[key], src, key)
        wl = _mat_wavelengths(variables, cube.shape[2], src)
    elif suffix == ".npy":
        try:
            arr = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise CubeFormatError(src, "(file)", f"not a readable .npy array ({e})", "save it with numpy.save") from e
        cube = _as_cube(arr, src, "(array)")
    else:
        raise FieldError(
            src,
            "(path)",
            f"unknown kind of cube file {p.suffix!r}",
            "give a corrected cube (.h5), an ENVI .hdr, a .mat or a .npy (H, W, bands) array",
        )
    cube = np.ascontiguousarray(cube)
    return ImageCube(cube, np.isfinite(cube).all(axis=2), wl, src)


# --- our own dataset scenes -------------------------------------------------------------------------


def load_scene(folder: str | os.PathLike) -> LabeledCube:
    """A scene folder of a dataset made by datasets/make.py (cube.h5 + labels.h5); background -1."""
    from spectralgrasp.cube.cubefile import read_cube
    from spectralgrasp.datasets.make import read_labels

    folder = Path(folder)
    cube = read_cube(folder / "cube.h5")
    lab = read_labels(folder / "labels.h5")
    if lab.class_id.shape != cube.valid.shape:
        raise FieldError(
            str(folder / "labels.h5"),
            "class_id",
            f"shape {lab.class_id.shape} differs from the cube's {cube.valid.shape}",
            "regenerate the scene",
        )
    labels = np.where(cube.valid, lab.class_id, -1).astype(np.int32)
    return LabeledCube(
        cube.reflectance, labels, cube.wavelength_nm, lab.class_names, -1, str(folder), "reflectance", "class_id"
    )


def load_labeled(
    path: str | os.PathLike,
    labels: str | os.PathLike | None = None,
    cube_key: str | None = None,
    labels_key: str | None = None,
) -> LabeledCube:
    """Dispatch on the path: .mat -> load_mat, .hdr -> load_envi, a scene folder -> load_scene."""
    p = Path(path)
    if p.is_dir():
        return load_scene(p)
    if p.suffix.lower() == ".mat":
        return load_mat(p, labels, cube_key, labels_key)
    if p.suffix.lower() == ".hdr":
        return load_envi(p, labels)
    raise FieldError(
        str(p),
        "(path)",
        f"unknown kind of file {p.suffix!r}",
        "give a .mat file, an ENVI .hdr or a dataset scene folder",
    )


__all__ = [
    "LabeledCube",
    "ImageCube",
    "read_image_cube",
    "load_mat",
    "load_envi",
    "load_scene",
    "load_labeled",
    "KNOWN_MAT_KEYS",
    "INDIAN_PINES",
    "SALINAS",
    "PAVIA_UNIVERSITY",
    "PAVIA_CENTRE",
]
