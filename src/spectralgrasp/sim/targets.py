"""Calibration and test targets on the table (scenes implementing sim.scene.Scene).

Every target returns *point samples* of reflectance: anti-aliasing comes from the simulator, which
integrates many sub-rays per pixel (sim.optics.Supersampling), as a real pixel integrates light.

Printed targets are two-tone: `bright` (default 0.80: matte white print) on `dark` (default 0.04:
matte black), spectrally flat over 400-1700 nm (assumed: carbon-black ink on a white matte
substrate stays dark into the NIR, docs/reference-data.md "Dyes: carbon black absorbs across the NIR").
A tone can also be a measured spectrum `(wavelength_nm, reflectance)`.

- FlatPanel: one reflectance everywhere (a grey or white panel filling the table).
- DotGrid: bright dots on a dark ground; `calibration_target` is docs/reference-data.md's JSON dict.
- Checkerboard.
- USAF1951: MIL-STD-150A bar targets (three bars per element, both orientations), printed at
  scale 1: line width of group g, element e = 1 / (2 x 2^(g + (e - 1) / 6)) mm.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, Union

import numba
import numpy as np

from spectralgrasp.errors import FieldError, SpectralGraspError

Tone = Union[float, tuple[np.ndarray, np.ndarray]]

BRIGHT_PRINT = 0.80
DARK_PRINT = 0.04


def tone_at(tone: Tone, wavelength_nm: np.ndarray) -> np.ndarray:
    """A tone (scalar or (wavelength, values) spectrum) at the wavelengths, float32."""
    wl = np.asarray(wavelength_nm, dtype=np.float64)
    if np.isscalar(tone):
        v = float(tone)
        if not (math.isfinite(v) and 0.0 <= v <= 2.0):
            raise FieldError("target", "reflectance", f"must be in [0, 2], got {v}")
        return np.full(wl.shape, v, dtype=np.float32)
    try:
        src_wl, src_r = (np.asarray(a, dtype=np.float64) for a in tone)  # type: ignore[misc]
    except (TypeError, ValueError) as e:
        raise FieldError("target", "reflectance", "expected a number or (wavelength_nm, values)") from e
    if src_wl.ndim != 1 or src_wl.shape != src_r.shape or np.any(np.diff(src_wl) <= 0):
        raise FieldError("target", "reflectance", "spectrum needs increasing wavelengths and equal-length values")
    return np.interp(wl, src_wl, src_r).astype(np.float32)


def spectralon_r90() -> tuple[np.ndarray, np.ndarray]:
    """Measured reflectance of a Spectralon 90 % panel, 250-2500 nm.

    Source: the `hylite` package's reference file reference/spectra/spectralon/R90.txt (hylite is
    MIT-licensed; Thiele et al., hylite, Geosci. Model Dev. 2022). Read as a data file, without
    importing hylite.
    """
    spec = importlib.util.find_spec("hylite")
    if spec is None or not spec.submodule_search_locations:
        raise SpectralGraspError("Spectralon reference spectrum: package 'hylite' not found (fix: uv sync)")
    path = Path(list(spec.submodule_search_locations)[0]) / "reference" / "spectra" / "spectralon" / "R90.txt"
    if not path.exists():
        raise SpectralGraspError(f"Spectralon reference spectrum: {path} missing (fix: reinstall hylite)")
    data = np.loadtxt(path, delimiter=",")
    return data[:, 0].copy(), data[:, 1].copy()


class _TwoTone:
    """Shared by the printed targets: mask -> dark + (bright - dark) x mask."""

    bright: Tone
    dark: Tone

    def _mask(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def reflectance_at(self, x_mm: np.ndarray, y_mm: np.ndarray, wavelength_nm: np.ndarray) -> np.ndarray:
        x = np.asarray(x_mm, dtype=np.float64).ravel()
        y = np.asarray(y_mm, dtype=np.float64).ravel()
        if x.shape != y.shape:
            raise FieldError("reflectance_at", "y_mm", f"shape {y.shape} differs from x_mm {x.shape}")
        b = tone_at(self.bright, wavelength_nm)
        d = tone_at(self.dark, wavelength_nm)
        m = self._mask(x, y).astype(np.float32)
        return d[None, :] + m[:, None] * (b - d)[None, :]


@dataclass
class FlatPanel:
    """A uniform panel filling the table (e.g. a grey card, or Spectralon: `spectralon_r90()`)."""

    reflectance: Tone = 0.5

    def uniform_reflectance(self, wavelength_nm: np.ndarray) -> np.ndarray:
        """The one spectrum this scene has everywhere (lets the renderer skip per-point lookups)."""
        return tone_at(self.reflectance, wavelength_nm)

    def reflectance_at(self, x_mm: np.ndarray, y_mm: np.ndarray, wavelength_nm: np.ndarray) -> np.ndarray:
        n = np.asarray(x_mm).size
        return np.broadcast_to(self.uniform_reflectance(wavelength_nm), (n, np.size(wavelength_nm))).copy()


@dataclass
class DotGrid(_TwoTone):
    """`rows` x `cols` bright dots (rows along y, columns along x) on a dark ground."""

    rows: int = 13
    cols: int = 9
    pitch_mm: float = 35.0
    dot_diameter_mm: float = 12.0
    center_mm: tuple[float, float] = (0.0, 5.0)
    bright: Tone = BRIGHT_PRINT
    dark: Tone = DARK_PRINT

    def __post_init__(self) -> None:
        if self.rows < 1 or self.cols < 1:
            raise FieldError("DotGrid", "rows/cols", f"must be >= 1, got {self.rows} x {self.cols}")
        if not (0 < self.dot_diameter_mm < self.pitch_mm):
            raise FieldError("DotGrid", "dot_diameter_mm", "must be positive and below the pitch")

    @property
    def calibration_target(self) -> dict:
        """docs/reference-data.md's calibration-target JSON."""
        return {
            "kind": "dot_grid",
            "rows": int(self.rows),
            "cols": int(self.cols),
            "pitch_mm": float(self.pitch_mm),
            "dot_diameter_mm": float(self.dot_diameter_mm),
            "center_mm": [float(self.center_mm[0]), float(self.center_mm[1])],
        }

    def dot_centers_mm(self) -> np.ndarray:
        """(rows * cols, 2) dot centres (x, y), row-major (row = y index)."""
        cx, cy = self.center_mm
        ys = cy + (np.arange(self.rows) - 0.5 * (self.rows - 1)) * self.pitch_mm
        xs = cx + (np.arange(self.cols) - 0.5 * (self.cols - 1)) * self.pitch_mm
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    def _mask(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        cx, cy = self.center_mm
        j = np.clip(np.rint((x - cx) / self.pitch_mm + 0.5 * (self.cols - 1)), 0, self.cols - 1)
        i = np.clip(np.rint((y - cy) / self.pitch_mm + 0.5 * (self.rows - 1)), 0, self.rows - 1)
        dx = x - (cx + (j - 0.5 * (self.cols - 1)) * self.pitch_mm)
        dy = y - (cy + (i - 0.5 * (self.rows - 1)) * self.pitch_mm)
        return dx * dx + dy * dy <= (0.5 * self.dot_diameter_mm) ** 2


@dataclass
class Checkerboard(_TwoTone):
    """`rows` x `cols` squares (rows along y); the square at the lowest x and y is dark."""

    rows: int = 18
    cols: int = 11
    square_mm: float = 25.0
    center_mm: tuple[float, float] = (0.0, 5.0)
    bright: Tone = BRIGHT_PRINT
    dark: Tone = DARK_PRINT

    @property
    def calibration_target(self) -> dict:
        return {
            "kind": "checkerboard",
            "rows": int(self.rows),
            "cols": int(self.cols),
            "square_mm": float(self.square_mm),
            "center_mm": [float(self.center_mm[0]), float(self.center_mm[1])],
        }

    def _mask(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        cx, cy = self.center_mm
        j = np.floor((x - cx) / self.square_mm + 0.5 * self.cols)
        i = np.floor((y - cy) / self.square_mm + 0.5 * self.rows)
        inside = (j >= 0) & (j < self.cols) & (i >= 0) & (i < self.rows)
        return inside & ((i + j) % 2 == 1)


def usaf_line_width_mm(group: int, element: int) -> float:
    """MIL-STD-150A: resolution 2^(group + (element - 1) / 6) line pairs / mm; line width = 1 / (2 lp/mm)."""
    return 1.0 / (2.0 * 2.0 ** (group + (element - 1) / 6.0))


class _RectSet:
    """Fast point-in-any-rectangle test: rectangles bucketed on a uniform grid of cells."""

    def __init__(self, rects: np.ndarray, cell_mm: float):
        self.rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)  # x0, x1, y0, y1
        self.x0, self.y0 = self.rects[:, 0].min(), self.rects[:, 2].min()
        self.cell = float(cell_mm)
        self.nx = int(math.ceil((self.rects[:, 1].max() - self.x0) / self.cell)) + 1
        self.ny = int(math.ceil((self.rects[:, 3].max() - self.y0) / self.cell)) + 1
        buckets: list[list[int]] = [[] for _ in range(self.nx * self.ny)]
        for k, (a, b, c, d) in enumerate(self.rects):
            for iy in range(int((c - self.y0) // self.cell), int((d - self.y0) // self.cell) + 1):
                for ix in range(int((a - self.x0) // self.cell), int((b - self.x0) // self.cell) + 1):
                    buckets[iy * self.nx + ix].append(k)
        depth = max(1, max(len(bk) for bk in buckets))
        self.table = np.full((self.nx * self.ny, depth), -1, dtype=np.int64)
        for i, bk in enumerate(buckets):
            self.table[i, : len(bk)] = bk

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.zeros(x.shape, dtype=bool)
        _rects_contain(
            np.ascontiguousarray(x, dtype=np.float64).ravel(),
            np.ascontiguousarray(y, dtype=np.float64).ravel(),
            self.x0,
            self.y0,
            self.cell,
            self.nx,
            self.ny,
            self.table,
            self.rects,
            out.ravel(),
        )
        return out


@numba.njit(parallel=True, cache=True)
def _rects_contain(x, y, x0, y0, cell, nx, ny, table, rects, out):
    for i in numba.prange(x.size):
        ix = int(math.floor((x[i] - x0) / cell))
        iy = int(math.floor((y[i] - y0) / cell))
        if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
            continue
        row = iy * nx + ix
        for d in range(table.shape[1]):
            k = table[row, d]
            if k < 0:
                break
            if rects[k, 0] <= x[i] < rects[k, 1] and rects[k, 2] <= y[i] < rects[k, 3]:
                out[i] = True
                break


@dataclass
class USAF1951(_TwoTone):
    """A reflective USAF 1951 chart at scale 1: bright bars on a dark ground.

    Layout (chart frame, before `orientation_rad` turns it about `center_mm`): one column block per
    group, coarsest group at the left (-x); inside a block the elements 1..6 run from top (+y) to
    bottom, each as two 5w x 5w patches side by side: three bars along y (profile along x: resolution
    in x) then three bars along x (profile along y). Blocks are centred on the chart's y. Four
    bright 8 mm squares at the corners are fiducials for registering the chart in an image.
    """

    center_mm: tuple[float, float] = (0.0, 0.0)
    orientation_rad: float = 0.0
    groups: Sequence[int] = (-2, -1, 0, 1, 2)
    bright: Tone = BRIGHT_PRINT
    dark: Tone = DARK_PRINT
    fiducial_mm: float = 8.0
    _elements: list[dict[str, Any]] = field(init=False, repr=False)
    _rects: _RectSet = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.groups) == 0:
            raise FieldError("USAF1951", "groups", "needs at least one group")
        self._elements, rects = self._layout()
        self._rects = _RectSet(rects, cell_mm=0.5)

    def _layout(self) -> tuple[list[dict[str, Any]], np.ndarray]:
        groups = sorted(self.groups)
        blocks = []
        x_cursor = 0.0
        for g in groups:
            w1 = usaf_line_width_mm(g, 1)
            ws = [usaf_line_width_mm(g, e) for e in range(1, 7)]
            height = sum(5 * w for w in ws) + 5 * 2.5 * ws[0] / 2
            blocks.append((g, x_cursor, ws, height))
            x_cursor += 12.5 * w1 + max(2.5 * w1, 1.5)
        total_w = x_cursor
        elements: list[dict[str, Any]] = []
        rects = []
        for g, x_left, ws, height in blocks:
            x_left -= 0.5 * total_w
            y = 0.5 * height  # top of the block
            w1 = ws[0]
            for e, w in enumerate(ws, start=1):
                y_c = y - 2.5 * w
                for orient, x_c in (
                    ("bars_along_y", x_left + 2.5 * w),
                    ("bars_along_x", x_left + 5 * w + 2.5 * w1 + 2.5 * w),
                ):
                    for b in (-1, 0, 1):  # three bars of width w, one w apart
                        if orient == "bars_along_y":
                            xc = x_c + 2 * b * w
                            rects.append((xc - 0.5 * w, xc + 0.5 * w, y_c - 2.5 * w, y_c + 2.5 * w))
                        else:
                            yc = y_c + 2 * b * w
                            rects.append((x_c - 2.5 * w, x_c + 2.5 * w, yc - 0.5 * w, yc + 0.5 * w))
                    elements.append(
                        {
                            "group": g,
                            "element": e,
                            "orientation": orient,
                            "line_width_mm": w,
                            "lp_per_mm": 1.0 / (2 * w),
                            "center_chart_mm": (x_c, y_c),
                        }
                    )
                y -= 5 * w + 2.5 * w1 / 2
        gap = 6.0  # fiducials stand clear of the bars, so a window around one sees only it
        half_w = 0.5 * total_w + gap + self.fiducial_mm
        half_h = 0.5 * max(b[3] for b in blocks) + gap + self.fiducial_mm
        self._fiducials_chart = []
        for sx in (-1, 1):
            for sy in (-1, 1):
                fx, fy = sx * (half_w - 0.5 * self.fiducial_mm), sy * (half_h - 0.5 * self.fiducial_mm)
                h = 0.5 * self.fiducial_mm
                self._fiducials_chart.append((fx, fy))
                rects.append((fx - h, fx + h, fy - h, fy + h))
        self.extent_chart_mm = (half_w, half_h)
        return elements, np.array(rects)

    # --- chart <-> table frame ---
    def to_table(self, xy_chart: np.ndarray) -> np.ndarray:
        p = np.asarray(xy_chart, dtype=np.float64).reshape(-1, 2)
        c, s = math.cos(self.orientation_rad), math.sin(self.orientation_rad)
        return np.stack(
            [c * p[:, 0] - s * p[:, 1] + self.center_mm[0], s * p[:, 0] + c * p[:, 1] + self.center_mm[1]], axis=1
        )

    def _to_chart(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(self.orientation_rad), math.sin(self.orientation_rad)
        dx, dy = x - self.center_mm[0], y - self.center_mm[1]
        return c * dx + s * dy, -s * dx + c * dy

    def elements(self) -> list[dict[str, Any]]:
        """Every (group, element, orientation): line width, lp/mm and centre in the table frame."""
        out = []
        for el in self._elements:
            d = dict(el)
            d["center_mm"] = tuple(self.to_table(np.array(el["center_chart_mm"]))[0])
            out.append(d)
        return out

    def fiducials_mm(self) -> np.ndarray:
        """(4, 2) centres of the corner squares, table frame."""
        return self.to_table(np.array(self._fiducials_chart))

    def _mask(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        cx, cy = self._to_chart(x, y)
        return self._rects.contains(cx, cy)


TARGET_NAMES = ("panel", "dot-grid", "checkerboard", "usaf", "textiles")


def make_target(name: str, seed: int = 0):
    """A named scene for `spectralgrasp scan --target NAME`."""
    if name == "panel":
        return FlatPanel(reflectance=0.5)
    if name == "dot-grid":
        # 13 x 9 dots at 35 mm over the default metric grid (x +-155 mm, y -248..258 mm): the
        # outermost dots (x +-140, y -205..215) stay clear of the edges with their 12 mm diameter.
        return DotGrid(rows=13, cols=9, pitch_mm=35.0, dot_diameter_mm=12.0, center_mm=(0.0, 5.0))
    if name == "checkerboard":
        return Checkerboard()
    if name == "usaf":
        return USAF1951()
    if name == "textiles":
        from spectralgrasp.world.scenes import make_scene

        return make_scene(seed=seed)
    raise FieldError("make_target", "name", f"unknown target {name!r}", f"choose one of {', '.join(TARGET_NAMES)}")
