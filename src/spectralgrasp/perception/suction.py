"""Suction points: where on a piece to put the Bernoulli cup.

The paper takes the geometric centroid of the object. That fails exactly where sorting is hard:
the centroid of an L-shaped or partly covered piece can lie off the piece, or on the piece that
covers it, and then the cup lifts the wrong cloth (or nothing). A non-contact cup also needs its
whole footprint on the cloth: the air film leaks wherever the cup overhangs an edge.

Default ("clearance"): the Euclidean distance transform (scipy) of the object's *visible* mask, in
mm on the cube's grid, gives at every pixel the distance to the nearest point that is not this
piece (table, or another piece). Pieces lying on the target are kept further off by
`cover_margin_mm` (the cup's jet lifts the loose edge of a piece on top). The score is that
clearance; candidates are its local maxima, best first, at least `min_separation_mm` apart. A
candidate's footprint fits when the clearance exceeds the cup radius plus `margin_mm`; when no
pixel has that clearance there is no point and the reason says how much room there was.

The cup diameter is a parameter: the paper gives none; docs/reference-data.md assumes 30 mm for
~50 mm pieces (commercial non-contact grippers come from ~20 mm to 100 mm).

"centroid" reproduces the paper (one candidate at the centroid; footprint checked the same way).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Union

import numpy as np

from spectralgrasp.devices.cup import CUP_DIAMETER_MM
from spectralgrasp.errors import FieldError
from spectralgrasp.perception.objects import Grid
from spectralgrasp.perception.types import DetectedObject, SuctionCandidate

Method = Literal["clearance", "centroid"]
# pieces lying on the object: a bool mask of the image, a function of the window -> that mask in it
# (cover_window), or None
Cover = Union[np.ndarray, Callable[[int, int, int, int], np.ndarray], None]


@dataclass(frozen=True)
class SuctionConfig:
    cup_diameter_mm: float = CUP_DIAMETER_MM  # devices.cup: assumed (unverified), a parameter
    margin_mm: float = 1.0  # the footprint must clear every edge by this (mask edge uncertainty ~1 px)
    cover_margin_mm: float = 5.0  # extra distance kept from pieces lying on the target
    method: Method = "clearance"
    max_candidates: int = 5
    min_separation_mm: float = 10.0

    def __post_init__(self) -> None:
        if not self.cup_diameter_mm > 0:
            raise FieldError("SuctionConfig", "cup_diameter_mm", f"must be > 0, got {self.cup_diameter_mm}")
        if self.method not in ("clearance", "centroid"):
            raise FieldError("SuctionConfig", "method", f"unknown method {self.method!r}", "use clearance or centroid")
        if self.max_candidates < 1:
            raise FieldError("SuctionConfig", "max_candidates", f"must be >= 1, got {self.max_candidates}")

    @property
    def needed_clearance_mm(self) -> float:
        return self.cup_diameter_mm / 2 + self.margin_mm


def clearance_map(
    mask: np.ndarray, cover: np.ndarray | None, grid: Grid, cover_margin_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """(edge clearance, score) in mm over `mask`'s pixels (0 outside): the distance to the nearest
    pixel not in `mask`, and that reduced near `cover` (the pieces lying on it)."""
    from scipy.ndimage import distance_transform_edt

    samp = (abs(grid.dy_mm), abs(grid.dx_mm))
    padded = np.pad(mask, 1)  # the image border is an edge too
    edge = distance_transform_edt(padded, sampling=samp)[1:-1, 1:-1]
    score = edge.copy()
    if cover is not None and cover.any():
        d_cover = distance_transform_edt(~cover, sampling=samp)
        score = np.minimum(score, d_cover - cover_margin_mm)
    score[~mask] = 0.0
    return edge, score


def _clearance_window(obj: DetectedObject, grid: Grid, cfg: SuctionConfig, cover: Cover):
    """(window mask, its grid, edge clearance, score) of clearance_map around `obj`, or None for an
    empty mask. The window pads the object's box by more than the cup radius plus the cover margin,
    so every value up to that clearance is what the whole image would give (a pixel outside the
    window is farther than that from any of the object's pixels)."""
    m = obj.mask
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))  # the box, not every pixel
    if rows.size == 0:
        return None
    pad = int(np.ceil((cfg.needed_clearance_mm + cfg.cover_margin_mm) / min(abs(grid.dx_mm), abs(grid.dy_mm)))) + 2
    r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, m.shape[0])
    c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, m.shape[1])
    sub = m[r0:r1, c0:c1]
    sub_grid = Grid(grid.x_mm[c0:c1], grid.y_mm[r0:r1])
    cov = cover(r0, r1, c0, c1) if callable(cover) else (cover[r0:r1, c0:c1] if cover is not None else None)
    edge, score = clearance_map(sub, cov, sub_grid, cfg.cover_margin_mm)
    return sub, sub_grid, edge, score


def best_point(
    obj: DetectedObject, grid: Grid, cfg: SuctionConfig = SuctionConfig(), cover: Cover = None
) -> tuple[tuple[float, float], float] | None:
    """(xy_mm, score) of the object's pixel of largest score (clearance, kept off `cover`), whether
    or not the whole cup fits there; None for an empty mask (the loop's last resort tries it)."""
    win = _clearance_window(obj, grid, cfg, cover)
    if win is None:
        return None
    _, sub_grid, _, score = win
    r, c = np.unravel_index(int(np.argmax(score)), score.shape)
    return (float(sub_grid.x_mm[c]), float(sub_grid.y_mm[r])), float(score[r, c])


def suction_candidates(
    obj: DetectedObject, grid: Grid, cfg: SuctionConfig = SuctionConfig(), cover: Cover = None
) -> tuple[tuple[SuctionCandidate, ...], str]:
    """(ranked candidates whose footprint fits, reason when there are none) for one object.

    `cover`: bool mask of the pieces lying on this one (None: nothing), or a function
    (r0, r1, c0, c1) -> that mask in the window (cover_window: only the window is computed)."""
    from skimage.feature import peak_local_max

    win = _clearance_window(obj, grid, cfg, cover)
    if win is None:
        return (), "no suction point: empty mask"
    sub, sub_grid, edge, score = win
    need = cfg.needed_clearance_mm
    best = float(edge.max())

    def cand(r: int, c: int) -> SuctionCandidate:
        fits = bool(sub[r, c] and edge[r, c] > need and score[r, c] > need)
        return SuctionCandidate(
            xy_mm=(float(sub_grid.x_mm[c]), float(sub_grid.y_mm[r])),
            score=float(score[r, c]),
            clearance_mm=float(min(edge[r, c], score[r, c])) if sub[r, c] else 0.0,
            footprint_fits=fits,
        )

    if cfg.method == "centroid":
        cx, cy = obj.centroid_mm
        c = int(np.argmin(np.abs(sub_grid.x_mm - cx)))
        r = int(np.argmin(np.abs(sub_grid.y_mm - cy)))
        k = cand(r, c)
        if k.footprint_fits:
            return (k,), ""
        where = "off the visible part" if not sub[r, c] else f"{k.clearance_mm:.1f} mm from an edge"
        return (), f"no suction point: the centroid is {where} (the {cfg.cup_diameter_mm:g} mm cup needs {need:.1f} mm)"
    ok = sub & (edge > need) & (score > need)
    if not ok.any():
        if best > need:
            return (), (
                f"no suction point: the {cfg.cup_diameter_mm:g} mm cup fits only next to a piece lying on it "
                f"(cover margin {cfg.cover_margin_mm:g} mm)"
            )
        return (), (
            f"no suction point: the {cfg.cup_diameter_mm:g} mm cup does not fit on the visible part "
            f"(largest clearance {best:.1f} mm, needs {need:.1f} mm)"
        )
    sep_px = max(int(round(cfg.min_separation_mm / max(abs(grid.dx_mm), abs(grid.dy_mm)))), 1)
    pts = peak_local_max(
        np.where(ok, score, 0.0),
        min_distance=sep_px,
        num_peaks=cfg.max_candidates,
        exclude_border=False,
        labels=ok.astype(np.int32),
    )
    if len(pts) == 0:  # a flat plateau has no strict maximum: take its best pixel
        pts = np.array([np.unravel_index(np.argmax(np.where(ok, score, -np.inf)), ok.shape)])
    cands = sorted((cand(int(r), int(c)) for r, c in pts), key=lambda k: -k.score)
    return tuple(cands[: cfg.max_candidates]), ""


def cover_mask(labels: np.ndarray, on_top: tuple[int, ...]) -> np.ndarray | None:
    """bool mask of the segments `on_top` (None if there are none)."""
    if not on_top:
        return None
    return np.isin(labels, np.asarray(on_top))


def cover_window(labels: np.ndarray, on_top: tuple[int, ...]):
    """cover_mask restricted to the window suction_candidates looks at (a function of it), or None."""
    if not on_top:
        return None
    ids = np.asarray(on_top)
    return lambda r0, r1, c0, c1: np.isin(labels[r0:r1, c0:c1], ids)


def footprint_on(mask: np.ndarray, xy_mm: tuple[float, float], grid: Grid, diameter_mm: float) -> bool:
    """Does the cup footprint (a disk, pixel centres within the radius) at xy lie wholly on `mask`?
    (The experiment checks its candidates against the ground truth with this.)"""
    x, y = xy_mm
    r_mm = diameter_mm / 2
    cs = np.flatnonzero(np.abs(grid.x_mm - x) <= r_mm)
    rs = np.flatnonzero(np.abs(grid.y_mm - y) <= r_mm)
    if cs.size == 0 or rs.size == 0:
        return False
    X, Y = np.meshgrid(grid.x_mm[cs], grid.y_mm[rs])
    inside = (X - x) ** 2 + (Y - y) ** 2 <= r_mm**2
    # the disk must not reach past the image either
    if (
        x - r_mm < grid.x_mm.min() - abs(grid.dx_mm) / 2
        or x + r_mm > grid.x_mm.max() + abs(grid.dx_mm) / 2
        or y - r_mm < grid.y_mm.min() - abs(grid.dy_mm) / 2
        or y + r_mm > grid.y_mm.max() + abs(grid.dy_mm) / 2
    ):
        return False
    return bool(mask[np.ix_(rs, cs)][inside].all())


__all__ = [
    "SuctionConfig",
    "clearance_map",
    "suction_candidates",
    "best_point",
    "cover_mask",
    "cover_window",
    "footprint_on",
]
