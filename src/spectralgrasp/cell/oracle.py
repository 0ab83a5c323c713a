"""Ground-truth perception: the ORACLE stand-in and upper bound for the sorting loop.

It reads the simulated scene's own ground truth (which piece is on top where, its true material) on
a grid, and produces exactly what real perception produces (`perception.types.DetectedObject` with
suction candidates, and a `PickDecision`). It never looks at the cube's spectra: with it the
sorting experiment measures the cell alone (cup, arm, physics, loop) — an upper bound on what any
classifier can reach, and labelled "oracle" wherever it is used.

Suction candidates: the distance transform of the visible part gives each pixel's clearance (distance
to the nearest edge of the visible part, which includes the edge of any piece lying on it); the
candidates are the clearance maxima, best first; `footprint_fits` when the clearance is at least the
cup radius. The decision is perception's own decider under the cell's rules
(`perception.decide.cell_rules`: largest clearance first, a partial footprint when none fits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from spectralgrasp.cell.layout import FIELD_OF_VIEW_MM
from spectralgrasp.devices.cup import CUP_DIAMETER_MM
from spectralgrasp.perception.decide import cell_rules, decide
from spectralgrasp.perception.types import DetectedObject, SuctionCandidate
from spectralgrasp.world import materials
from spectralgrasp.world.scenes import TextileScene


def fibre_of(label: str | None) -> str | None:
    """The fibre of a class label ('wool/black' -> 'wool'; a bare fibre passes through)."""
    if label is None:
        return None
    return label.split("/")[0]


def suction_candidates(
    visible: np.ndarray, x_mm: np.ndarray, y_mm: np.ndarray, cup_radius_mm: float, n: int = 3
) -> tuple[SuctionCandidate, ...]:
    """Ranked cup centres on a visible mask (clearance maxima at least a cup radius apart)."""
    from scipy.ndimage import distance_transform_edt

    if not visible.any():
        return ()
    rows, cols = np.nonzero(visible)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    visible, x_mm, y_mm = visible[r0:r1, c0:c1], x_mm[c0:c1], y_mm[r0:r1]
    dy = float(y_mm[1] - y_mm[0]) if y_mm.size > 1 else 1.0
    dx = float(x_mm[1] - x_mm[0]) if x_mm.size > 1 else 1.0
    clear = distance_transform_edt(np.pad(visible, 1), sampling=(dy, dx))[1:-1, 1:-1]
    out = []
    c = clear.copy()
    yy, xx = np.meshgrid(y_mm, x_mm, indexing="ij")
    for _ in range(n):
        k = int(np.argmax(c))
        r, col = divmod(k, c.shape[1])
        if c[r, col] <= 0:
            break
        cl = float(clear[r, col])
        out.append(
            SuctionCandidate(
                (float(x_mm[col]), float(y_mm[r])), score=cl, clearance_mm=cl, footprint_fits=cl >= cup_radius_mm
            )
        )
        c[(xx - x_mm[col]) ** 2 + (yy - y_mm[r]) ** 2 < cup_radius_mm**2] = 0.0
    return tuple(out)


def ground_truth_objects(
    scene: TextileScene, x_mm: np.ndarray, y_mm: np.ndarray, cup_radius_mm: float, min_area_mm2: float = 100.0
) -> list[DetectedObject]:
    gt = scene.ground_truth(x_mm, y_mm)
    dy, dx = float(y_mm[1] - y_mm[0]), float(x_mm[1] - x_mm[0])
    below = gt.instance_stack[..., 1:] if gt.instance_stack.shape[-1] > 1 else np.full(gt.instance_id.shape + (1,), -1)
    objects = []
    for i in np.unique(gt.instance_id[gt.instance_id >= 0]):
        vis = gt.instance_id == i
        area = float(vis.sum()) * dx * dy
        if area < min_area_mm2:
            continue
        rows, cols = np.nonzero(vis)
        xs, ys = x_mm[cols], y_mm[rows]
        cov = np.cov(np.stack([xs, ys])) if xs.size > 2 else np.eye(2)
        w, v = np.linalg.eigh(cov)
        label = materials.CLASS_NAMES[int(gt.instance_class[i])]
        covered = bool((below == i).any())
        objects.append(
            DetectedObject(
                object_id=int(i),
                label=label,
                confidence=1.0,
                class_scores={label: 1.0},
                mask=vis,
                area_mm2=area,
                centroid_mm=(float(xs.mean()), float(ys.mean())),
                axes_rad=float(math.atan2(v[1, 1], v[0, 1])),
                axis_lengths_mm=(float(4 * math.sqrt(max(w[1], 0))), float(4 * math.sqrt(max(w[0], 0)))),
                bbox_mm=(float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())),
                covered=covered,
                suction=suction_candidates(vis, x_mm, y_mm, cup_radius_mm),
                reason="oracle",
            )
        )
    return objects


@dataclass
class OraclePerceiver:
    """(cube or None) -> (objects, decision) from the scene's ground truth (ORACLE, an upper bound).

    `scene_source` returns the scene as it lies now (SimCell.current_scene). The grid is the cube's
    when a cube is given, else `grid_mm` over the field of view.
    """

    scene_source: Callable[[], TextileScene]
    bins: dict[str, str]
    cup_radius_mm: float = CUP_DIAMETER_MM / 2
    grid_mm: float = 1.0
    field_of_view_mm: tuple[float, float, float, float] = FIELD_OF_VIEW_MM
    name: str = "oracle (ground truth)"

    def __call__(self, cube=None, excluded_xy_mm: Sequence[tuple[float, float]] = ()):
        if cube is not None:
            x, y = np.asarray(cube.x_mm), np.asarray(cube.y_mm)
        else:
            x0, x1, y0, y1 = self.field_of_view_mm
            x = np.arange(x0, x1, self.grid_mm) + self.grid_mm / 2
            y = np.arange(y0, y1, self.grid_mm) + self.grid_mm / 2
        objects = ground_truth_objects(self.scene_source(), x, y, self.cup_radius_mm)
        rules = cell_rules(self.bins)
        return objects, decide(objects, rules, cup_radius_mm=self.cup_radius_mm, excluded_xy_mm=excluded_xy_mm)
