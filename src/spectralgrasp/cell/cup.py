"""The Bernoulli cup in the simulated cell: a force model whose outcome the physics decides.

A Bernoulli (non-contact) gripper blows a radial jet between its face and the work: the fast flow's
low pressure pulls the surface up, viscous and supply pressure push back at small gaps, which gives
a stable levitation gap (Li & Kagawa 2014, J. Eng. Mech. 140(9); docs/reference-data.md). The paper's cup
has a screen net on its outlet, so a lifted textile rests against the net and is carried with it.

Model, evaluated on `n_samples` points spread evenly over the cup's disc (radius `radius_mm`, 30 mm
diameter by default: devices.cup) every control period:

* At each point the pieces whose (thin, rigid, possibly tilted) plate covers the point are ordered by
  height. The top one gets the full suction pressure; each ply below gets it reduced by the ply
  transmission `ply_transmission` per ply above it (textiles are porous: flow through the top ply
  also pulls the one under it, which is how double picks happen; Dini et al. 2009).
* The pressure falls with the gap h between the cup face and the piece's top surface:
  p(h) = p0 for h <= h0, p0 exp(-(h - h0) / decay) beyond, 0 beyond `reach_mm`.
* Each piece gets the sum of its points' forces (area per point x p), applied at their centroid
  (so a piece caught at its edge is lifted at its edge: it tilts, may slide off, or is dragged).
* A piece whose top reaches the face (gap <= `hold_gap_mm`) with at least `hold_area_fraction`
  of the disc where it is the top ply is held against the net (a weld constraint from then on); one
  caught by a sliver keeps being pulled but is not held and falls when it slips out of reach. A ply
  pressed against a held one (the cup pushed down onto a pile) is held too when the pull through
  the held ply beats 1.5 x its weight: the double pick.
* Off: all holds and forces stop; the pieces fall where physics puts them.

The numbers are assumed (no source gives a textile Bernoulli cup's pressure curve): p0 = 1 kPa over a
30 mm disc lifts ~0.7 N, ~190 x the weight of a 50 x 50 mm, 150 g/m^2 piece, so any piece that a good
fraction of the disc covers is taken; the 2 mm decay makes the lift fall to its weight ~12 mm away.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from spectralgrasp.devices.cup import CUP_DIAMETER_MM
from spectralgrasp.world.scenes import points_in_polygon


@dataclass(frozen=True)
class CupParams:
    diameter_mm: float = CUP_DIAMETER_MM  # devices.cup: 30 mm assumed for ~50 mm pieces
    pressure_pa: float = 1000.0  # assumed: suction pressure at the levitation gap
    full_gap_mm: float = 1.0  # h0: pressure is full up to this gap
    decay_mm: float = 2.0  # assumed e-folding length of the lift with the gap
    reach_mm: float = 15.0  # no pull beyond this gap
    ply_transmission: float = 0.01  # assumed: fraction of the pull that reaches the ply below a porous ply
    hold_gap_mm: float = 1.2  # a piece this close to the face rests on the net
    hold_area_fraction: float = 0.3  # ... and is held if at least this much of the disc pulls on it
    n_rings: int = 6  # sample points: concentric rings (1, 6, 12, ... points)
    body_height_mm: float = 40.0  # cup body (collision cylinder) above the face

    @property
    def radius_mm(self) -> float:
        return self.diameter_mm / 2

    def sample_points(self) -> np.ndarray:
        """(n, 2) points of the disc in the cup frame (mm), each standing for an equal area."""
        return _disc_points(self.radius_mm, self.n_rings)

    def pressure(self, gap_mm: np.ndarray) -> np.ndarray:
        g = np.asarray(gap_mm, float)
        p = self.pressure_pa * np.exp(-np.maximum(g - self.full_gap_mm, 0.0) / self.decay_mm)
        return np.where(g <= self.reach_mm, p, 0.0)


@functools.lru_cache(maxsize=8)
def _disc_points(radius_mm: float, n_rings: int) -> np.ndarray:
    # ring k (radius k dr) carries 6 k points: each stands for ~pi dr^2 / 3 of the disc
    pts = [np.zeros((1, 2))]
    for k in range(1, n_rings):
        r = radius_mm * k / (n_rings - 0.5)
        n = 6 * k
        a = 2 * math.pi * (np.arange(n) + 0.5 * (k % 2)) / n
        pts.append(np.column_stack([r * np.cos(a), r * np.sin(a)]))
    out = np.concatenate(pts)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class PlateState:
    """A piece as the cup sees it: a thin plate (world frame, mm)."""

    index: int
    centre_mm: np.ndarray  # (3,) body origin = mid-plane centre
    rotation: np.ndarray  # (3, 3) body -> world
    polygon_mm: np.ndarray  # (N, 2) outline in the body frame
    half_thickness_mm: float
    radius_mm: float  # bounding radius of the outline


@dataclass(frozen=True)
class CupForces:
    """What the cup does to each piece this period."""

    force_n: dict[int, float]  # piece index -> upward force (N)
    point_mm: dict[int, np.ndarray]  # piece index -> where it acts (world, mm)
    area_fraction: dict[int, float]  # piece index -> fraction of the disc pulling on it (any strength)
    gap_mm: dict[int, float]  # piece index -> least gap between face and its top in the disc
    top_area_fraction: dict[int, float]  # piece index -> fraction of the disc where it is the top ply


def near_plates(
    params: CupParams, face_mm: np.ndarray, centres_mm: np.ndarray, radii_mm: np.ndarray, held: set[int]
) -> np.ndarray:
    """Indices of the plates that can be under the disc (vectorised pre-filter for cup_forces)."""
    d = np.hypot(centres_mm[:, 0] - face_mm[0], centres_mm[:, 1] - face_mm[1])
    ok = (d <= radii_mm + params.radius_mm + 1.0) & (centres_mm[:, 2] <= face_mm[2] + 5.0)
    ok &= centres_mm[:, 2] >= face_mm[2] - params.reach_mm - 60.0  # far below (a bin floor): out of reach
    idx = set(np.flatnonzero(ok).tolist()) | set(held)
    return np.array(sorted(idx), dtype=int)


def cup_forces(params: CupParams, face_mm: np.ndarray, plates: list[PlateState], held: set[int]) -> CupForces:
    """The cup's pull on the plates (pre-filtered with near_plates) under the disc at `face_mm`.

    The cup points straight down (the arm keeps the tool vertical); held plates still shade the
    plies below them, and their own force is not needed (the weld carries them).
    """
    pts = params.sample_points() + face_mm[:2]
    n = pts.shape[0]
    da_m2 = math.pi * (params.radius_mm * 1e-3) ** 2 / n
    heights = []  # (plate, top surface height at each point or nan)
    for pl in plates:
        nrm = pl.rotation[:, 2]
        if abs(nrm[2]) < 0.2:
            continue  # standing on edge: no top face to pull
        # point on the plate's mid plane above each sample point, then into the body frame
        dz = -(nrm[0] * (pts[:, 0] - pl.centre_mm[0]) + nrm[1] * (pts[:, 1] - pl.centre_mm[1])) / nrm[2]
        world = np.column_stack([pts, pl.centre_mm[2] + dz])
        local = (world - pl.centre_mm) @ pl.rotation
        inside = points_in_polygon(local[:, :2], pl.polygon_mm)
        if not inside.any():
            continue
        top = world[:, 2] + pl.half_thickness_mm / abs(nrm[2])
        heights.append((pl.index, np.where(inside, top, np.nan)))
    out = CupForces({}, {}, {}, {}, {})
    if not heights:
        return out
    idx = [i for i, _ in heights]
    h = np.stack([z for _, z in heights])  # (k, n)
    covered = np.isfinite(h)
    hz = np.where(covered, h, -np.inf)
    # plies above each plate at each point
    above = (hz[None, :, :] > hz[:, None, :] + 1e-6) & covered[None, :, :]
    n_above = above.sum(axis=1)  # (k, n)
    gap = face_mm[2] - np.where(covered, h, np.nan)
    p = np.where(covered, params.pressure(np.nan_to_num(gap, nan=1e9)) * params.ply_transmission**n_above, 0.0)
    for row, i in enumerate(idx):
        m = covered[row]
        f_pts = p[row] * da_m2
        f = float(f_pts.sum())
        out.area_fraction[i] = float(m.mean())
        out.top_area_fraction[i] = float((m & (n_above[row] == 0)).mean())
        out.gap_mm[i] = float(np.nanmin(gap[row][m]))
        if f <= 0.0:
            continue
        c = (f_pts[:, None] * np.column_stack([pts, h[row]])[:, :3]).sum(0) / f
        out.force_n[i] = f
        out.point_mm[i] = np.nan_to_num(c)
    return out
