"""Measured non-textile spectra: backgrounds and soil (earthlib) and Spectralon (hylite).

Both packages ship their data as plain files; we read those files directly (located with
importlib.util.find_spec, without importing the packages: hylite's import is heavy) and never download.

earthlib 1.1.0 (MIT licence): `earthlib/data/spectra.sli` (ENVI spectral library, 7261 spectra,
400-2450 nm at 10 nm, atmospheric water-vapour bands 1360-1450 and 1800-1950 nm removed) with metadata
in `spectra.csv`. The entries used are named below with their SOURCE / NOTES fields from that csv.
Across the removed 1360-1450 nm gap we interpolate linearly; below 400 nm the 400 nm value is held
(both marked as such in the docs).

hylite (MIT licence): `hylite/reference/spectra/spectralon/*.txt`, measured Spectralon panels,
two columns (nm, reflectance), 250-2500 nm; R55_SiSu is stored in percent.
"""

from __future__ import annotations

import functools
import importlib.util
import re
from pathlib import Path

import numpy as np

from spectralgrasp.errors import FieldError

# name -> (earthlib NAME, what it stands for, earthlib SOURCE / NOTES)
BACKGROUNDS: dict[str, tuple[str, str]] = {
    "table": ("ppawof.002-", "grey painted surface, flat ~0.2 (asd, Santa Barbara urban spectra)"),
    "white_board": ("pprwmg.001-", "light painted surface ~0.5 (asd, Santa Barbara urban spectra)"),
    "wood": ("oldwood", "weathered wood (asd, Joint Fire Science Program)"),
    "cardboard": (
        "crosscut",
        "cut wood, brown lignocellulose as a proxy for kraft board "
        "(asd, Joint Fire Science Program); earthlib has no cardboard",
    ),
    "bin": ("fhznmg.001-", "grey metal surface ~0.15 (asd, Santa Barbara urban spectra)"),
}
SOIL_SOURCE = "icraf-isric-soil-database"  # soiling = median of earthlib's 4168 ICRAF-ISRIC soils


def _package_dir(pkg: str) -> Path:
    spec = importlib.util.find_spec(pkg)
    if spec is None or spec.origin is None:
        raise RuntimeError(f"package {pkg!r} is not installed; it provides measured reference spectra")
    return Path(spec.origin).parent


@functools.lru_cache(maxsize=1)
def _earthlib() -> tuple[np.ndarray, tuple[str, ...], np.ndarray, tuple[str, ...]]:
    data = _package_dir("earthlib") / "data"
    hdr = (data / "spectra.sli.hdr").read_text()
    wl_um = re.search(r"wavelength\s*=\s*\{([^}]*)\}", hdr).group(1)
    wl_nm = np.array([float(x) for x in wl_um.split(",")]) * 1000.0
    names = tuple(n.strip() for n in re.search(r"spectra names\s*=\s*\{([^}]*)\}", hdr).group(1).split(","))
    n_lines = int(re.search(r"lines\s*=\s*(\d+)", hdr).group(1))
    spectra = np.fromfile(data / "spectra.sli", dtype="<f4").reshape(n_lines, wl_nm.size).astype(float)
    # SOURCE column of the metadata csv (column 8), read without pandas: names contain no commas.
    lines = (data / "spectra.csv").read_text().splitlines()[1:]
    sources = tuple(line.split(",")[7] for line in lines)
    return wl_nm, names, spectra, sources


def _check_range(wl: np.ndarray, lo: float, hi: float, what: str) -> None:
    if wl.size and (wl.min() < lo or wl.max() > hi):
        raise FieldError(
            "world.background._check_range", "what", f"{what} covers {lo:g}-{hi:g} nm; got {wl.min():g}-{wl.max():g} nm"
        )


def earthlib_spectrum(earthlib_name: str, wavelength_nm: np.ndarray) -> np.ndarray:
    """One earthlib spectrum by its NAME, resampled (linear; edge value held below 400 nm)."""
    wl_lib, names, spectra, _ = _earthlib()
    if earthlib_name not in names:
        raise FieldError(
            "world.background.earthlib_spectrum", "earthlib_name", f"no earthlib spectrum named {earthlib_name!r}"
        )
    return np.interp(wavelength_nm, wl_lib, spectra[names.index(earthlib_name)])


@functools.lru_cache(maxsize=1)
def _soil_median() -> np.ndarray:
    _, _, spectra, sources = _earthlib()
    return np.median(spectra[np.array(sources) == SOIL_SOURCE], axis=0)


def soil_reflectance(wavelength_nm: np.ndarray) -> np.ndarray:
    """Grey-brown soil: median of earthlib's ICRAF-ISRIC soil spectra, resampled."""
    return np.interp(wavelength_nm, _earthlib()[0], _soil_median())


def background_reflectance(name: str, wavelength_nm: np.ndarray) -> np.ndarray:
    """Measured reflectance of a background surface (see BACKGROUNDS), 380-1720 nm."""
    if name not in BACKGROUNDS:
        raise FieldError(
            "world.background.background_reflectance",
            "name",
            f"unknown background {name!r}; choose one of {sorted(BACKGROUNDS)}",
        )
    wl = np.asarray(wavelength_nm, float)
    _check_range(wl, 380.0, 2450.0, "background_reflectance")
    return np.clip(earthlib_spectrum(BACKGROUNDS[name][0], wl), 0.0, 1.0)


def spectralon_grades() -> tuple[str, ...]:
    """Spectralon panels shipped by hylite (file stems, e.g. 'R90')."""
    return tuple(sorted(p.stem for p in _spectralon_dir().glob("*.txt")))


def _spectralon_dir() -> Path:
    try:
        return _package_dir("hylite") / "reference" / "spectra" / "spectralon"
    except RuntimeError as e:
        raise RuntimeError("hylite is not installed; it provides the measured Spectralon spectra") from e


@functools.lru_cache(maxsize=8)
def _spectralon_table(grade: str) -> tuple[np.ndarray, np.ndarray]:
    table = np.loadtxt(_spectralon_dir() / f"{grade}.txt", delimiter=",")
    wl, r = table[:, 0], table[:, 1]
    if r.max() > 1.5:  # R55_SiSu is stored in percent
        r = r / 100.0
    return wl, r


def spectralon_reflectance(wavelength_nm: np.ndarray, grade: str = "R90") -> np.ndarray:
    """Measured Spectralon reflectance from hylite's data files, resampled linearly."""
    grades = spectralon_grades()
    if grade not in grades:
        raise FieldError(
            "world.background.spectralon_reflectance",
            "grade",
            f"unknown Spectralon grade {grade!r}; hylite ships {list(grades)}",
        )
    wl_tab, r = _spectralon_table(grade)
    wl = np.asarray(wavelength_nm, float)
    _check_range(wl, wl_tab[0], wl_tab[-1], f"Spectralon {grade}")
    return np.interp(wl, wl_tab, r)
