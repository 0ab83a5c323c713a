"""Textile scenes on a table, with per-pixel ground truth.

A scene is a set of ~5 x 5 cm textile pieces (docs/reference-data.md, "textiles") lying on a grey table, either
*discrete* (no overlap, at least `min_gap_mm` apart) or *cluttered* (random overlaps and stacks,
several layers). Every piece is one placement of a *physical sample* (`PhysicalSample`: fibre, dye,
its own SampleVariation, its own cut outline and yarn texture); the same physical sample can lie in
several scenes, which is what a split by sample is about (datasets/splits.py).

Geometry (table frame, mm, see cube/geometry.py):

* Outline: a square of side `piece_size_mm` (size and aspect jittered) traced by
  4 x `edge_points_per_side` vertices, each pushed along the local normal by smoothed noise of
  `edge_jitter_mm` -> irregular hand-cut edges. Stored in the sample's own frame (centre at 0).
* Folded corner: with `fold_probability`, the part of the outline beyond a fold line near one
  corner is reflected over that line (a flat fold): the piece then shows its *front* where it was
  not folded and its *back* (slightly different shade: `back_dye_load_factor`, less sheen) on the
  flap, and the table (or what lies below) where the corner was.
* Pose: centre (x_mm, y_mm), yaw_rad; z_mm = height of the piece's underside (0 on the table,
  the top of the stack below it otherwise, with `fabric_thickness_mm` per ply).

Lookups use a surface raster at `raster_mm` (0.25 mm, below the cube's ~0.6 mm pixels): cell ->
surface index 2 i (front of instance i) or 2 i + 1 (back), -1 table. `reflectance_at` and
`ground_truth` read the same raster, so labels and spectra agree exactly.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal, Sequence

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.world import materials, texture

Layout = Literal["discrete", "cluttered"]
LAYOUTS = ("discrete", "cluttered")
# The recognition experiment's four fibres (paper, "Textile Recognition Experiment").
PAPER_FIBRES = ("linen", "wool", "silk", "acetate")


@dataclass(frozen=True)
class SceneConfig:
    """Named parameters of the scene generator. Sizes from docs/reference-data.md; everything else assumed (why)."""

    # Placement area (x0, x1, y0, y1), mm: inside the default corrected grid (cube.geometry
    # default_grid: x +-155, y -248..258 mm) with a margin so that no piece touches the scan's edge.
    area_mm: tuple[float, float, float, float] = (-140.0, 140.0, -230.0, 240.0)
    raster_mm: float = 0.25  # lookup raster; assumed: ~1/2.5 of a cube pixel (0.6 mm)
    piece_size_mm: float = 50.0  # docs/reference-data.md: "~5 x 5 cm pieces"
    size_jitter_frac: float = 0.08  # assumed: hand-cut pieces, +-4 mm
    aspect_jitter_frac: float = 0.05  # assumed
    edge_points_per_side: int = 12
    edge_jitter_mm: float = 0.8  # assumed: scissor cuts wander ~1 mm; fraying adds a little
    fold_probability: float = 0.25  # assumed: a quarter of waste pieces lie with a corner turned over
    fold_depth_frac: tuple[float, float] = (0.12, 0.30)  # fold line distance from the corner / side
    fold_angle_jitter_rad: float = 0.25  # fold line's tilt off the perpendicular to the diagonal
    # Back face: assumed: piece-dyed fabrics show ~15 % less dye on the back (face yarns take more dye)
    # and the back of a glossy weave (satin/charmeuse silk) is matte.
    back_dye_load_factor: float = 0.85
    back_gloss_factor: float = 0.3
    fabric_thickness_mm: float = 0.5  # assumed: light/medium woven fabrics are 0.2-0.8 mm thick
    min_gap_mm: float = 10.0  # discrete layout: least edge-to-edge distance between pieces
    n_pieces_discrete: int = 16  # the recognition experiment's 16 samples (paper)
    n_pieces_cluttered: int = 20
    # Cluttered: assumed, chosen for piles like the paper's sorting photos (a few loose heaps): with
    # these, pieces keep ~60 % of their area visible on average and stacks reach 5-8 plies.
    cluster_count: tuple[int, int] = (2, 4)  # piles per scene (inclusive range)
    cluster_sigma_mm: float = 45.0  # spread of piece centres around a pile's centre
    stack_probability: float = 0.15  # chance a piece is dropped right onto an earlier one
    stack_offset_mm: float = 12.0  # std of its offset from that piece's centre
    weave_pitch_mm: tuple[float, float] = (0.3, 1.0)  # thread pitch range (fine silk .. coarse linen)
    wrinkle_amplitude: float = 0.06  # diffuse shading contrast of wrinkles (+-6 %)
    wrinkle_wavelength_mm: tuple[float, float] = (10.0, 40.0)
    sheen_contrast: float = 1.0  # specular term varies 0..2 x its mean over wrinkle slopes
    light_azimuth_rad: float = math.pi / 2  # direction (table frame) the lamp light comes from
    max_placement_attempts: int = 2000  # per piece
    placement_restarts: int = 20  # discrete: start the layout afresh when random placement jams
    table: str = "table"  # background name for materials.background_reflectance

    def __post_init__(self) -> None:
        x0, x1, y0, y1 = self.area_mm
        if not (x1 > x0 and y1 > y0):
            raise FieldError(
                "SceneConfig", "area_mm", f"empty area {self.area_mm}", "give (x0, x1, y0, y1) with x1 > x0, y1 > y0"
            )
        for name in ("raster_mm", "piece_size_mm", "fabric_thickness_mm"):
            if not getattr(self, name) > 0:
                raise FieldError("SceneConfig", name, f"must be > 0, got {getattr(self, name)}")
        if self.min_gap_mm < 0:
            raise FieldError("SceneConfig", "min_gap_mm", f"must be >= 0, got {self.min_gap_mm}")
        if not 0.0 <= self.fold_probability <= 1.0:
            raise FieldError("SceneConfig", "fold_probability", "must be in [0, 1]")
        if self.edge_points_per_side < 1:
            raise FieldError("SceneConfig", "edge_points_per_side", "must be >= 1")


@dataclass(frozen=True, eq=False)
class PhysicalSample:
    """One physical piece of cloth: what stays the same wherever it is placed."""

    sample_id: str
    fibre: str
    dye: str
    class_id: int  # materials.material_id(fibre, dye): index into materials.CLASS_NAMES
    variation: materials.SampleVariation
    outline_mm: np.ndarray  # (N, 2) polygon in the sample's own frame, centre at the origin
    weave_pitch_mm: float
    texture_seed: int  # seeds the yarn-irregularity lattice (a property of the cloth)

    def to_dict(self) -> dict[str, Any]:
        return {
            "sample_id": self.sample_id,
            "fibre": self.fibre,
            "dye": self.dye,
            "class_id": self.class_id,
            "variation": dataclasses.asdict(self.variation),
            "outline_mm": self.outline_mm.tolist(),
            "weave_pitch_mm": self.weave_pitch_mm,
            "texture_seed": self.texture_seed,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PhysicalSample":
        return cls(
            d["sample_id"],
            d["fibre"],
            d["dye"],
            int(d["class_id"]),
            materials.SampleVariation(**d["variation"]),
            np.asarray(d["outline_mm"], dtype=np.float64),
            float(d["weave_pitch_mm"]),
            int(d["texture_seed"]),
        )


@dataclass(frozen=True, eq=False)
class TextilePiece:
    """One placed piece (one instance of a scene)."""

    instance_id: int
    sample_id: str
    fibre: str
    dye: str
    class_id: int
    variation: materials.SampleVariation
    x_mm: float  # pose: centre of the (unfolded) outline, table frame
    y_mm: float
    z_mm: float  # height of the piece's underside above the table
    yaw_rad: float
    layer: int  # stacking order, 0 = lowest; a higher layer lies on top
    footprint_mm: np.ndarray  # (N, 2) the unfolded outline, table frame
    front_mm: np.ndarray  # (M, 2) the part showing its front face (outline minus the folded corner)
    back_mm: np.ndarray  # (K, 2) the folded-over flap showing the back face; (0, 2) if not folded
    fold_line_mm: np.ndarray | None  # (2, 2) two points of the fold line, or None

    @property
    def folded(self) -> bool:
        return self.back_mm.shape[0] > 0

    @property
    def pose(self) -> tuple[float, float, float, float]:
        return (self.x_mm, self.y_mm, self.z_mm, self.yaw_rad)

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["variation"] = dataclasses.asdict(self.variation)
        for k in ("footprint_mm", "front_mm", "back_mm"):
            d[k] = d[k].tolist()
        d["fold_line_mm"] = None if self.fold_line_mm is None else self.fold_line_mm.tolist()
        return d


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Per-pixel labels of a scene on a grid (pixel (i, j) is (x_mm[j], y_mm[i]))."""

    x_mm: np.ndarray
    y_mm: np.ndarray
    class_id: np.ndarray  # int16 (H, W), materials.CLASS_NAMES index of the top piece; -1 table
    instance_id: np.ndarray  # int16 (H, W), top-most instance; -1 table
    back_side: np.ndarray  # bool (H, W), the top piece shows its back (folded flap)
    layer_count: np.ndarray  # int8 (H, W), number of pieces stacked at the pixel
    instance_stack: np.ndarray  # int16 (H, W, K), instances at the pixel from the top down, -1 padded
    # Per instance (index = instance_id), from the fine raster, not the grid:
    visible_fraction: np.ndarray  # float64 (n,), visible area / own full area
    visible_area_mm2: np.ndarray
    full_area_mm2: np.ndarray
    instance_class: np.ndarray  # int16 (n,)
    instance_sample: tuple[str, ...]


def _params_check(layout: str) -> None:
    if layout not in LAYOUTS:
        raise FieldError("make_scene", "layout", f"unknown layout {layout!r}", f"choose one of {list(LAYOUTS)}")


# --- polygons ----------------------------------------------------------------------------------


def polygon_area(p: np.ndarray) -> float:
    """Shoelace area (absolute) of a simple polygon (N, 2)."""
    if p.shape[0] < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _clip_halfplane(poly: np.ndarray, q: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman against one line: keep the part with (p - q) . n <= 0."""
    out = []
    m = poly.shape[0]
    d = (poly - q) @ n
    for i in range(m):
        a, b = poly[i], poly[(i + 1) % m]
        da, db = d[i], d[(i + 1) % m]
        if da <= 0:
            out.append(a)
        if (da <= 0) != (db <= 0):
            t = da / (da - db)
            out.append(a + t * (b - a))
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def points_in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd ray casting, vectorised over points."""
    x, y = pts[:, 0:1], pts[:, 1:2]
    xa, ya = poly[:, 0], poly[:, 1]
    xb, yb = np.roll(xa, -1), np.roll(ya, -1)
    crosses = (ya > y) != (yb > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = xa + (y - ya) * (xb - xa) / (yb - ya)
    return np.count_nonzero(crosses & (x < xi), axis=1) % 2 == 1


def _point_segment_distance(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Least distance from each point (n, 2) to the closed polygon's edges -> (n,)."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    ap = pts[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nkj,kj->nk", ap, ab) / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-18), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.sqrt(((pts[:, None, :] - closest) ** 2).sum(-1)).min(axis=1)


def _segments_cross(p: np.ndarray, q: np.ndarray) -> bool:
    """Does any edge of polygon p properly cross any edge of polygon q?"""
    a1, a2 = p, np.roll(p, -1, axis=0)
    b1, b2 = q, np.roll(q, -1, axis=0)

    def orient(o, a, b):
        return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])

    A1, A2 = a1[:, None, :], a2[:, None, :]
    B1, B2 = b1[None, :, :], b2[None, :, :]
    d1 = orient(B1, B2, A1)
    d2 = orient(B1, B2, A2)
    d3 = orient(A1, A2, B1)
    d4 = orient(A1, A2, B2)
    return bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def polygon_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Edge-to-edge distance between two simple polygons; 0 if they overlap or touch."""
    if p.shape[0] < 3 or q.shape[0] < 3:
        return math.inf
    if points_in_polygon(p, q).any() or points_in_polygon(q, p).any() or _segments_cross(p, q):
        return 0.0
    # For disjoint polygons the least distance is reached at a vertex of one of them.
    return float(min(_point_segment_distance(p, q).min(), _point_segment_distance(q, p).min()))


def _rotate(p: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return p @ np.array([[c, s], [-s, c]])


# --- physical samples ----------------------------------------------------------------------------


def make_outline(rng: np.random.Generator, config: SceneConfig) -> np.ndarray:
    """A hand-cut ~square outline (N, 2), counter-clockwise, centred at the origin."""
    size = config.piece_size_mm * (1.0 + config.size_jitter_frac * rng.standard_normal())
    aspect = 1.0 + config.aspect_jitter_frac * rng.standard_normal()
    w, h = size * math.sqrt(aspect), size / math.sqrt(aspect)
    k = config.edge_points_per_side
    t = np.arange(4 * k) / k  # perimeter parameter, corners at integers
    side, f = np.floor(t).astype(int), t - np.floor(t)
    corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    pts = corners[side] + f[:, None] * (corners[(side + 1) % 4] - corners[side])
    normals = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])[side]
    # Smoothed noise along the perimeter (circular 3-tap average): wandering cuts, not zig-zags.
    e = rng.standard_normal(4 * k)
    e = (np.roll(e, 1) + e + np.roll(e, -1)) / math.sqrt(3.0)
    return pts + (config.edge_jitter_mm * e)[:, None] * normals


def make_sample(
    rng: np.random.Generator,
    sample_id: str,
    fibre: str,
    dye: str,
    difficulty: str | materials.Difficulty = "realistic",
    config: SceneConfig | None = None,
) -> PhysicalSample:
    """Draw one physical sample (its variation, outline and texture)."""
    config = config or SceneConfig()
    variation = materials.sample_variation(rng, difficulty)
    outline = make_outline(rng, config)
    lo, hi = config.weave_pitch_mm
    pitch = float(lo + (hi - lo) * rng.random())
    return PhysicalSample(
        sample_id,
        fibre,
        dye,
        materials.material_id(fibre, dye),
        variation,
        outline,
        pitch,
        int(rng.integers(0, 2**31 - 1)),
    )


def make_samples(
    seed: int | np.random.Generator,
    fibres: Sequence[str],
    dyes: Sequence[str],
    n_per_class: int,
    difficulty: str | materials.Difficulty = "realistic",
    config: SceneConfig | None = None,
    prefix: str = "S",
) -> list[PhysicalSample]:
    """A pool of n_per_class physical samples of every (fibre, dye); ids '<prefix><class>-<k>'."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    out = []
    for f in fibres:
        for d in dyes:
            for k in range(n_per_class):
                out.append(
                    make_sample(rng, f"{prefix}{materials.material_id(f, d):02d}-{k:03d}", f, d, difficulty, config)
                )
    return out


# --- placement -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Fold:
    point: np.ndarray  # on the fold line, sample frame
    normal: np.ndarray  # unit, pointing towards the folded corner


def _draw_fold(rng: np.random.Generator, outline: np.ndarray, config: SceneConfig) -> _Fold | None:
    # Always draw the same count of numbers, so that a changed probability does not reshuffle.
    u, corner_pick, depth_u, tilt = rng.random(), rng.integers(0, 4), rng.random(), rng.standard_normal()
    if u >= config.fold_probability:
        return None
    k = config.edge_points_per_side
    corner = outline[int(corner_pick) * k]
    r = float(np.hypot(*corner))
    direction = corner / r
    side = 0.5 * (np.ptp(outline[:, 0]) + np.ptp(outline[:, 1]))
    lo, hi = config.fold_depth_frac
    depth = (lo + (hi - lo) * depth_u) * side  # along the diagonal from the corner
    ang = config.fold_angle_jitter_rad * max(-1.0, min(1.0, tilt / 2.0))
    c, s = math.cos(ang), math.sin(ang)
    normal = np.array([c * direction[0] - s * direction[1], s * direction[0] + c * direction[1]])
    return _Fold(corner - depth * direction, normal)


def _fold_polygons(outline: np.ndarray, fold: _Fold | None) -> tuple[np.ndarray, np.ndarray]:
    """(front, back) polygons in the sample frame."""
    if fold is None:
        return outline, np.zeros((0, 2))
    front = _clip_halfplane(outline, fold.point, fold.normal)
    corner = _clip_halfplane(outline, fold.point, -fold.normal)
    dist = (corner - fold.point) @ fold.normal
    back = corner - 2.0 * dist[:, None] * fold.normal[None, :]
    return front, back[::-1].copy()  # reflection flips orientation; keep counter-clockwise


def _inside_area(poly: np.ndarray, area: tuple[float, float, float, float]) -> bool:
    x0, x1, y0, y1 = area
    return bool(poly[:, 0].min() >= x0 and poly[:, 0].max() <= x1 and poly[:, 1].min() >= y0 and poly[:, 1].max() <= y1)


def _placed_polys(front: np.ndarray, back: np.ndarray, x: float, y: float, yaw: float) -> list[np.ndarray]:
    return [_rotate(p, yaw) + (x, y) for p in (front, back) if p.shape[0] >= 3]


def _place(
    rng: np.random.Generator, layout: str, shapes: list[tuple[np.ndarray, np.ndarray]], config: SceneConfig
) -> list[tuple[float, float, float]]:
    """Poses (x, y, yaw); a jammed random layout is started afresh (same generator: reproducible)."""
    for attempt in range(config.placement_restarts + 1):
        try:
            return _place_once(rng, layout, shapes, config)
        except FieldError:
            if attempt == config.placement_restarts:
                raise
    raise AssertionError("unreachable")


def _place_once(
    rng: np.random.Generator, layout: str, shapes: list[tuple[np.ndarray, np.ndarray]], config: SceneConfig
) -> list[tuple[float, float, float]]:
    """Poses (x, y, yaw) for each (front, back) shape; discrete keeps `min_gap_mm` between pieces.

    Discrete: random sequential placement, with candidate centres drawn only where a 1 mm free-space
    map says the piece's inscribed circle plus the gap still fits (otherwise late pieces would need
    thousands of blind tries); each candidate is then checked exactly on the polygons.
    """
    x0, x1, y0, y1 = config.area_mm
    poses: list[tuple[float, float, float]] = []
    placed: list[list[np.ndarray]] = []
    radii: list[float] = []
    if layout == "cluttered":
        lo, hi = config.cluster_count
        n_clusters = int(rng.integers(lo, hi + 1))
        margin = config.piece_size_mm
        clusters = np.column_stack(
            [rng.uniform(x0 + margin, x1 - margin, n_clusters), rng.uniform(y0 + margin, y1 - margin, n_clusters)]
        )
    else:
        free = _FreeSpace(config.area_mm)
    for k, (front, back) in enumerate(shapes):
        r_k = float(np.hypot(front[:, 0], front[:, 1]).max())
        r_in = float(_point_segment_distance(np.zeros((1, 2)), front)[0])
        for _attempt in range(config.max_placement_attempts):
            yaw = float(rng.uniform(0.0, 2.0 * math.pi))
            if layout == "discrete":
                xy = free.candidate(rng, r_in + config.min_gap_mm)
                if xy is None:
                    break
                x, y = xy
            elif poses and rng.random() < config.stack_probability:
                bx, by, _ = poses[int(rng.integers(0, len(poses)))]
                x, y = (
                    bx + config.stack_offset_mm * rng.standard_normal(),
                    by + config.stack_offset_mm * rng.standard_normal(),
                )
            else:
                cx, cy = clusters[int(rng.integers(0, len(clusters)))]
                x, y = (
                    cx + config.cluster_sigma_mm * rng.standard_normal(),
                    cy + config.cluster_sigma_mm * rng.standard_normal(),
                )
            polys = _placed_polys(front, back, x, y, yaw)
            if not all(_inside_area(p, config.area_mm) for p in polys):
                continue
            if layout == "discrete" and not _clear_of(polys, (x, y), r_k, poses, placed, radii, config.min_gap_mm):
                continue
            poses.append((x, y, yaw))
            placed.append(polys)
            radii.append(r_k)
            if layout == "discrete":
                free.occupy(polys)
            break
        if len(poses) != k + 1:
            raise FieldError(
                "make_scene",
                "n_pieces",
                f"could not place piece {k + 1} of {len(shapes)} ({layout}, min_gap_mm={config.min_gap_mm}, "
                f"area_mm={config.area_mm}, {config.placement_restarts} restarts)",
                "use fewer pieces, a smaller min_gap_mm or a larger area_mm",
            )
    return poses


class _FreeSpace:
    """1 mm occupancy map of the placement area and its distance transform (discrete layout)."""

    res_mm = 1.0

    def __init__(self, area_mm: tuple[float, float, float, float]):
        self.x0, x1, self.y0, y1 = area_mm
        self.occ = np.zeros(
            (int(math.ceil((y1 - self.y0) / self.res_mm)), int(math.ceil((x1 - self.x0) / self.res_mm))), bool
        )
        self._update()

    def _update(self) -> None:
        from scipy.ndimage import distance_transform_edt

        # distance to the nearest occupied cell or to the area's border
        padded = np.pad(~self.occ, 1, constant_values=False)
        self.dist_mm = distance_transform_edt(padded)[1:-1, 1:-1] * self.res_mm

    def occupy(self, polys: list[np.ndarray]) -> None:
        from skimage.draw import polygon as draw_polygon

        for p in polys:
            rr, cc = draw_polygon(
                (p[:, 1] - self.y0) / self.res_mm - 0.5, (p[:, 0] - self.x0) / self.res_mm - 0.5, self.occ.shape
            )
            self.occ[rr, cc] = True
        self._update()

    def candidate(self, rng: np.random.Generator, clearance_mm: float) -> tuple[float, float] | None:
        ok = np.flatnonzero(self.dist_mm.ravel() >= clearance_mm)
        if ok.size == 0:
            return None
        r, c = divmod(int(ok[rng.integers(0, ok.size)]), self.occ.shape[1])
        return (self.x0 + (c + rng.random()) * self.res_mm, self.y0 + (r + rng.random()) * self.res_mm)


def _clear_of(polys, centre, r, poses, placed, radii, gap) -> bool:
    for (px, py, _), other, r_o in zip(poses, placed, radii):
        if math.hypot(centre[0] - px, centre[1] - py) > r + r_o + gap:
            continue  # bounding circles already far enough apart
        for a in polys:
            for b in other:
                if polygon_distance(a, b) < gap:
                    return False
    return True


# --- the scene -----------------------------------------------------------------------------------


class TextileScene:
    """Textile pieces on a table: implements sim.scene.Scene and gives per-pixel ground truth."""

    def __init__(
        self,
        pieces: list[TextilePiece],
        samples: dict[str, PhysicalSample],
        config: SceneConfig,
        wrinkles: np.ndarray,
        seed: int | None = None,
        layout: str = "discrete",
    ):
        self.pieces = list(pieces)
        self.samples = dict(samples)
        self.config = config
        self.seed = seed
        self.layout = layout
        self._wrinkles = np.asarray(wrinkles, dtype=np.float64)  # (n, N_WAVES, 4): kx, ky, phase, weight
        self._spectra_cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self._rasterise()
        self._build_texture_params()

    # -- raster ---------------------------------------------------------------------------------
    def _rasterise(self) -> None:
        from skimage.draw import polygon as draw_polygon

        c = self.config
        x0, x1, y0, y1 = c.area_mm
        res = c.raster_mm
        nx, ny = int(math.ceil((x1 - x0) / res)), int(math.ceil((y1 - y0) / res))
        self._x0, self._y0, self._res = x0, y0, res
        surf = np.full((ny, nx), -1, dtype=np.int16)
        count = np.zeros((ny, nx), dtype=np.int8)
        height = np.zeros((ny, nx), dtype=np.float32)
        self._masks: list[tuple[int, int, np.ndarray]] = []
        z_of: list[float] = []
        for i, p in enumerate(sorted(self.pieces, key=lambda q: q.layer)):
            if p.instance_id != i:
                raise FieldError("TextileScene", "pieces", "instance ids must be 0..n-1 in layer order")
            polys = [q for q in (p.front_mm, p.back_mm) if q.shape[0] >= 3]
            allp = np.concatenate(polys)
            c0 = max(int(math.floor((allp[:, 0].min() - x0) / res)) - 1, 0)
            c1 = min(int(math.ceil((allp[:, 0].max() - x0) / res)) + 1, nx)
            r0 = max(int(math.floor((allp[:, 1].min() - y0) / res)) - 1, 0)
            r1 = min(int(math.ceil((allp[:, 1].max() - y0) / res)) + 1, ny)
            shape = (r1 - r0, c1 - c0)

            def fill(poly: np.ndarray) -> np.ndarray:
                m = np.zeros(shape, dtype=bool)
                if poly.shape[0] >= 3:
                    # pixel centre of cell (r, c) at continuous index (r, c): shift by half a cell
                    rr, cc = draw_polygon((poly[:, 1] - y0) / res - 0.5 - r0, (poly[:, 0] - x0) / res - 0.5 - c0, shape)
                    m[rr, cc] = True
                return m

            front, back = fill(p.front_mm), fill(p.back_mm)
            mask = front | back
            sub = (slice(r0, r1), slice(c0, c1))
            s = surf[sub]
            s[front & ~back] = 2 * i
            s[back] = 2 * i + 1  # the flap lies on the piece's own front
            count[sub] += mask.astype(np.int8)
            h = height[sub]
            z = float(h[mask].max()) if mask.any() else 0.0
            z_of.append(z)
            h[mask] = z + c.fabric_thickness_mm
            h[back] = z + 2 * c.fabric_thickness_mm
            self._masks.append((r0, c0, mask))
        self._surface = surf
        self._count = count
        # The pose's z comes from the stack below it (the generator passes z = 0).
        self.pieces = [dataclasses.replace(p, z_mm=z) for p, z in zip(sorted(self.pieces, key=lambda q: q.layer), z_of)]
        n = len(self.pieces)
        vis = np.bincount(surf[surf >= 0] // 2, minlength=n)[:n] if n else np.zeros(0)
        full = np.array([m.sum() for _, _, m in self._masks], dtype=np.float64)
        self._visible_area = vis * res * res
        self._full_area = full * res * res

    def _build_texture_params(self) -> None:
        n = len(self.pieces)
        params = texture.empty_params(2 * n)
        lattices = np.zeros((2 * n, texture.NOISE_LATTICE, texture.NOISE_LATTICE), dtype=np.float32)
        for i, p in enumerate(self.pieces):
            smp = self.samples[p.sample_id]
            lat = np.random.default_rng(smp.texture_seed).uniform(-1.0, 1.0, (texture.NOISE_LATTICE,) * 2)
            for side in (0, 1):
                row = params[2 * i + side]
                row[texture.P_CX], row[texture.P_CY] = p.x_mm, p.y_mm
                row[texture.P_COS], row[texture.P_SIN] = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
                row[texture.P_PITCH] = smp.weave_pitch_mm
                row[texture.P_WEAVE] = materials.weave_contrast(p.fibre)
                row[texture.P_WRINKLE] = self.config.wrinkle_amplitude
                row[texture.P_SHEEN] = self.config.sheen_contrast
                row[texture.P_WAVES :] = self._wrinkles[i].ravel()
                lattices[2 * i + side] = lat
        self._params = params
        self._lattices = lattices
        self._light = (math.cos(self.config.light_azimuth_rad), math.sin(self.config.light_azimuth_rad))

    # -- spectra --------------------------------------------------------------------------------
    def _spectra(self, wavelength_nm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(diffuse (2n + 1, n_wl) float32 with the table last, gloss (2n,) float64), cached."""
        wl = np.ascontiguousarray(wavelength_nm, dtype=np.float64)
        key = wl.tobytes()
        hit = self._spectra_cache.get(key)
        if hit is not None:
            return hit
        n = len(self.pieces)
        diffuse = np.zeros((2 * n + 1, wl.size), dtype=np.float32)
        gloss = np.zeros(2 * n, dtype=np.float64)
        per_sample: dict[tuple[str, int], tuple[np.ndarray, float]] = {}
        for i, p in enumerate(self.pieces):
            for side in (0, 1):
                k = (p.sample_id, side)
                if k not in per_sample:
                    per_sample[k] = self._surface_spectrum(p, side, wl)
                d, g = per_sample[k]
                diffuse[2 * i + side] = d
                gloss[2 * i + side] = g
        diffuse[-1] = materials.background_reflectance(self.config.table, wl)
        if len(self._spectra_cache) >= 4:
            self._spectra_cache.pop(next(iter(self._spectra_cache)))
        self._spectra_cache[key] = (diffuse, gloss)
        return diffuse, gloss

    def _surface_spectrum(self, p: TextilePiece, side: int, wl: np.ndarray) -> tuple[np.ndarray, float]:
        v = p.variation
        g = v.gloss if v.gloss is not None else materials.default_gloss(p.fibre) * v.gloss_scale
        if side == 1:
            g = g * self.config.back_gloss_factor
            v = dataclasses.replace(v, dye_load=v.dye_load * self.config.back_dye_load_factor, gloss=min(g, 1.0))
        r = materials.reflectance(p.fibre, p.dye, wl, v)
        g_eff = g * (1.0 - v.soiling)  # materials mixes soil areally over the glossy surface too
        return np.maximum(r - g_eff, 0.0), g_eff

    def surface_spectra(self, wavelength_nm: np.ndarray) -> np.ndarray:
        """Mean (texture-free) reflectance of each instance's front, (n, n_wl) float64."""
        d, g = self._spectra(wavelength_nm)
        return d[0:-1:2].astype(np.float64) + g[0::2, None]

    def reflectance_at(self, x_mm: np.ndarray, y_mm: np.ndarray, wavelength_nm: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x_mm, dtype=np.float64).ravel()
        y = np.ascontiguousarray(y_mm, dtype=np.float64).ravel()
        if x.shape != y.shape:
            raise FieldError("reflectance_at", "y_mm", f"shape {y.shape} differs from x_mm {x.shape}")
        diffuse, gloss = self._spectra(wavelength_nm)
        out = np.empty((x.size, diffuse.shape[1]), dtype=np.float32)
        if len(self.pieces) == 0:
            out[:] = diffuse[-1]
            return out
        texture.shade_points(
            x,
            y,
            self._surface,
            self._x0,
            self._y0,
            self._res,
            diffuse,
            gloss,
            self._params,
            self._lattices,
            self._light[0],
            self._light[1],
            out,
        )
        return out

    # -- ground truth ---------------------------------------------------------------------------
    def _cells(self, x_mm: np.ndarray, y_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        ny, nx = self._surface.shape
        ci = np.floor((np.asarray(x_mm, np.float64) - self._x0) / self._res).astype(np.int64)
        ri = np.floor((np.asarray(y_mm, np.float64) - self._y0) / self._res).astype(np.int64)
        return ri, ci, (ri >= 0) & (ri < ny), (ci >= 0) & (ci < nx)

    def surface_index(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Surface at points (any equal shapes): 2 i front / 2 i + 1 back of instance i, -1 table."""
        ri, ci, okr, okc = self._cells(x_mm, y_mm)
        ok = okr & okc
        out = np.full(np.shape(ri), -1, dtype=np.int16)
        out[ok] = self._surface[ri[ok], ci[ok]]
        return out

    def ground_truth(self, x_mm: np.ndarray, y_mm: np.ndarray) -> GroundTruth:
        """Labels on the grid x_mm (W,) x y_mm (H,): pixel (i, j) is the point (x_mm[j], y_mm[i])."""
        x = np.asarray(x_mm, dtype=np.float64)
        y = np.asarray(y_mm, dtype=np.float64)
        if x.ndim != 1 or y.ndim != 1:
            raise FieldError(
                "ground_truth",
                "x_mm/y_mm",
                f"expected 1-D grid axes, got {x.shape} and {y.shape}",
                "pass the cube's x_mm (W,) and y_mm (H,)",
            )
        ri, ci, okr, okc = self._cells(x, y)
        h, w = y.size, x.size
        surf = np.full((h, w), -1, dtype=np.int16)
        rows, cols = np.flatnonzero(okr), np.flatnonzero(okc)
        surf[np.ix_(rows, cols)] = self._surface[np.ix_(ri[rows], ci[cols])]
        count = np.zeros((h, w), dtype=np.int8)
        count[np.ix_(rows, cols)] = self._count[np.ix_(ri[rows], ci[cols])]
        instance = np.where(surf >= 0, surf // 2, -1).astype(np.int16)
        n = len(self.pieces)
        cls = np.array([p.class_id for p in self.pieces], dtype=np.int16)
        class_id = np.where(instance >= 0, cls[np.maximum(instance, 0)] if n else -1, -1).astype(np.int16)
        k_max = max(int(count.max()) if count.size else 0, 1)
        stack = np.full((h, w, k_max), -1, dtype=np.int16)
        filled = np.zeros((h, w), dtype=np.int64)
        for i in range(n - 1, -1, -1):  # from the top layer down
            r0, c0, m = self._masks[i]
            rsel = np.flatnonzero(okr & (ri >= r0) & (ri < r0 + m.shape[0]))
            csel = np.flatnonzero(okc & (ci >= c0) & (ci < c0 + m.shape[1]))
            if rsel.size == 0 or csel.size == 0:
                continue
            hit = m[np.ix_(ri[rsel] - r0, ci[csel] - c0)]
            rr, cc = np.nonzero(hit)
            gr, gc = rsel[rr], csel[cc]
            stack[gr, gc, filled[gr, gc]] = i
            filled[gr, gc] += 1
        with np.errstate(invalid="ignore", divide="ignore"):
            vis_frac = np.where(self._full_area > 0, self._visible_area / np.maximum(self._full_area, 1e-12), 0.0)
        return GroundTruth(
            x_mm=x.copy(),
            y_mm=y.copy(),
            class_id=class_id,
            instance_id=instance,
            back_side=(surf >= 0) & (surf % 2 == 1),
            layer_count=count,
            instance_stack=stack,
            visible_fraction=vis_frac,
            visible_area_mm2=self._visible_area.copy(),
            full_area_mm2=self._full_area.copy(),
            instance_class=cls,
            instance_sample=tuple(p.sample_id for p in self.pieces),
        )

    def to_dict(self) -> dict[str, Any]:
        """Everything needed to describe the scene (JSON-ready): pieces, samples, config, seed."""
        return {
            "seed": self.seed,
            "layout": self.layout,
            "config": dataclasses.asdict(self.config),
            "pieces": [p.to_dict() for p in self.pieces],
            "samples": [self.samples[k].to_dict() for k in sorted(self.samples)],
            "wrinkles": self._wrinkles.tolist(),
        }


# --- the generator -------------------------------------------------------------------------------


def _draw_wrinkles(rng: np.random.Generator, n: int, config: SceneConfig) -> np.ndarray:
    lo, hi = config.wrinkle_wavelength_mm
    waves = np.zeros((n, texture.N_WRINKLE_WAVES, 4))
    for i in range(n):
        lam = lo + (hi - lo) * rng.random(texture.N_WRINKLE_WAVES)
        ang = rng.uniform(0.0, 2 * math.pi, texture.N_WRINKLE_WAVES)
        k = 2 * math.pi / lam
        waves[i, :, 0] = k * np.cos(ang)
        waves[i, :, 1] = k * np.sin(ang)
        waves[i, :, 2] = rng.uniform(0.0, 2 * math.pi, texture.N_WRINKLE_WAVES)
        waves[i, :, 3] = rng.uniform(0.5, 1.0, texture.N_WRINKLE_WAVES)
    return waves


def _balanced_classes(rng: np.random.Generator, classes: list[tuple[str, str]], n: int) -> list[tuple[str, str]]:
    """n classes: every class once per round, in random order (balanced scenes)."""
    out: list[tuple[str, str]] = []
    while len(out) < n:
        out.extend(classes[i] for i in rng.permutation(len(classes)))
    return out[:n]


def make_scene(
    seed: int = 0,
    layout: Layout = "discrete",
    n_pieces: int | None = None,
    fibres: Sequence[str] | None = None,
    dyes: Sequence[str] | None = None,
    difficulty: str | materials.Difficulty = "realistic",
    config: SceneConfig | None = None,
    samples: Sequence[PhysicalSample] | None = None,
) -> TextileScene:
    """A reproducible scene: the same arguments give a bit-identical scene and ground truth.

    By default the pieces are new physical samples (ids 'seed<seed>-<k>') of the paper's four fibres
    x four dyes, classes balanced. Pass `samples` to place given physical samples instead (each once;
    `n_pieces`, `fibres`, `dyes` and `difficulty` are then ignored).
    """
    _params_check(layout)
    config = config or SceneConfig()
    ss_samples, ss_layout = np.random.SeedSequence(int(seed)).spawn(2)
    if samples is None:
        fibres = tuple(fibres) if fibres is not None else PAPER_FIBRES
        dyes = tuple(dyes) if dyes is not None else materials.DYES
        for f in fibres:
            if f not in materials.FIBRES:
                raise FieldError(
                    "make_scene", "fibres", f"unknown fibre {f!r}", f"choose from {list(materials.FIBRES)}"
                )
        for d in dyes:
            if d not in materials.DYES:
                raise FieldError("make_scene", "dyes", f"unknown dye {d!r}", f"choose from {list(materials.DYES)}")
        if n_pieces is None:
            n_pieces = config.n_pieces_discrete if layout == "discrete" else config.n_pieces_cluttered
        if n_pieces < 0:
            raise FieldError("make_scene", "n_pieces", f"must be >= 0, got {n_pieces}")
        rng_s = np.random.default_rng(ss_samples)
        classes = _balanced_classes(rng_s, [(f, d) for f in fibres for d in dyes], n_pieces)
        samples = [
            make_sample(rng_s, f"seed{seed}-{k:03d}", f, d, difficulty, config) for k, (f, d) in enumerate(classes)
        ]
    else:
        samples = list(samples)
        ids = [s.sample_id for s in samples]
        if len(set(ids)) != len(ids):
            raise FieldError(
                "make_scene", "samples", "a physical sample can lie only once in a scene", "pass distinct samples"
            )
    rng = np.random.default_rng(ss_layout)
    folds = [_draw_fold(rng, s.outline_mm, config) for s in samples]
    shapes = [_fold_polygons(s.outline_mm, f) for s, f in zip(samples, folds)]
    poses = _place(rng, layout, shapes, config)
    wrinkles = _draw_wrinkles(rng, len(samples), config)
    pieces = []
    for i, (s, fold, (front, back), (x, y, yaw)) in enumerate(zip(samples, folds, shapes, poses)):
        line = None
        if fold is not None:
            tangent = np.array([-fold.normal[1], fold.normal[0]])
            line = _rotate(np.stack([fold.point - 10 * tangent, fold.point + 10 * tangent]), yaw) + (x, y)
        pieces.append(
            TextilePiece(
                instance_id=i,
                sample_id=s.sample_id,
                fibre=s.fibre,
                dye=s.dye,
                class_id=s.class_id,
                variation=s.variation,
                x_mm=x,
                y_mm=y,
                z_mm=0.0,
                yaw_rad=yaw,
                layer=i,
                footprint_mm=_rotate(s.outline_mm, yaw) + (x, y),
                front_mm=_rotate(front, yaw) + (x, y),
                back_mm=(_rotate(back, yaw) + (x, y)) if back.shape[0] else np.zeros((0, 2)),
                fold_line_mm=line,
            )
        )
    return TextileScene(pieces, {s.sample_id: s for s in samples}, config, wrinkles, seed=seed, layout=layout)


__all__ = [
    "SceneConfig",
    "PhysicalSample",
    "TextilePiece",
    "GroundTruth",
    "TextileScene",
    "make_scene",
    "make_sample",
    "make_samples",
    "make_outline",
    "polygon_area",
    "polygon_distance",
    "LAYOUTS",
    "PAPER_FIBRES",
]
