"""Where things stand in the cell: table, PRISM, robot base, bins (the PRISM's table frame, mm).

Everything is placed in the cube's table frame (cube/geometry.py): x along the slit, y along the
scan, z up, origin at the nadir point on the table. The simulated cell uses it as MuJoCo's world
frame (in metres there), so a pick point from perception needs no conversion in the sim; a real cell
gets the table -> robot-base transform from `spectralgrasp calibrate robot`.

Placement (assumed; the paper only says "four designated collection boxes are positioned around the
workspace", Fig. "Textile experiment"):

* The scene area (world/scenes.py SceneConfig.area_mm: x +-140, y -230..240 mm) lies inside the
  corrected grid (x +-155, y -248..258 mm), so everything outside |y| > 260 mm or |x| > 160 mm is
  out of the PRISM's field of view: the bins stand there, and the arm parked over a bin does not
  shade the next scan.
* The robot base stands on the table 280 mm from the nadir point on the -x side. With NACHI MZ04
  kinematics (docs/reference-data.md: ~541 mm reach, shoulder 340 mm up) and a downward tool, every piece
  centre (x within +-115, y within -205..215) is 165-450 mm from the base axis: inside the
  reachable ring.
* Four bins, 130 x 130 mm, 80 mm walls, two at each end of the scan strip, just outside the field
  of view and 380-490 mm from the base axis: short transits that never pass over the base column.
* The PRISM housing hangs at the rig's working height (cube.geometry.WORKING_HEIGHT_MM, 348 mm) above nadir.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from spectralgrasp.cube.geometry import WORKING_HEIGHT_MM
from spectralgrasp.errors import FieldError
from spectralgrasp.world.scenes import SceneConfig

# x0, x1, y0, y1 (mm, table frame): the extent of the default corrected grid
# (cube.geometry.default_grid of the reference rig: x -155.0..155.0, y -247.7..257.9), rounded.
FIELD_OF_VIEW_MM: tuple[float, float, float, float] = (-155.0, 155.0, -248.0, 258.0)


@dataclass(frozen=True)
class Bin:
    name: str  # the material it collects
    centre_mm: tuple[float, float]  # floor centre, table frame
    size_mm: tuple[float, float] = (130.0, 130.0)
    wall_height_mm: float = 80.0
    wall_thickness_mm: float = 4.0

    def contains(self, xy_mm: np.ndarray) -> np.ndarray:
        """Which points (n, 2) lie inside the bin's walls."""
        p = np.atleast_2d(np.asarray(xy_mm, float))
        hx, hy = self.size_mm[0] / 2 - self.wall_thickness_mm, self.size_mm[1] / 2 - self.wall_thickness_mm
        return (np.abs(p[:, 0] - self.centre_mm[0]) <= hx) & (np.abs(p[:, 1] - self.centre_mm[1]) <= hy)


def _default_bins() -> tuple[Bin, ...]:
    return (
        Bin("linen", (-72.0, -340.0)),
        Bin("wool", (-72.0, 350.0)),
        Bin("silk", (68.0, -340.0)),
        Bin("acetate", (68.0, 350.0)),
    )


@dataclass(frozen=True)
class CellLayout:
    table_mm: tuple[float, float, float, float] = (-420.0, 200.0, -460.0, 470.0)  # x0, x1, y0, y1 of the table top
    table_thickness_mm: float = 30.0
    pick_area_mm: tuple[float, float, float, float] = SceneConfig.area_mm  # where the scenes lay pieces
    field_of_view_mm: tuple[float, float, float, float] = FIELD_OF_VIEW_MM
    robot_base_mm: tuple[float, float, float] = (-280.0, 0.0, 0.0)  # base frame origin, table frame
    robot_base_yaw_rad: float = 0.0  # base x axis along table +x
    prism_height_mm: float = WORKING_HEIGHT_MM  # the rig's working height (cube.geometry)
    prism_housing_size_mm: tuple[float, float, float] = (140.0, 100.0, 110.0)  # visual only: the arm may pass over it
    bins: tuple[Bin, ...] = field(default_factory=_default_bins)
    transit_height_mm: float = (
        150.0  # tool height for moves between table and bins (clears 80 mm walls + a hanging piece)
    )
    ready_xy_mm: tuple[float, float] = (-250.0, -300.0)  # parked, out of the field of view

    def __post_init__(self) -> None:
        names = [b.name for b in self.bins]
        if len(set(names)) != len(names):
            raise FieldError("CellLayout", "bins", f"bin names must be unique, got {names}")

    def bin(self, name: str) -> Bin:
        for b in self.bins:
            if b.name == name:
                return b
        raise FieldError("CellLayout", "bins", f"no bin named {name!r}", f"choose one of {[b.name for b in self.bins]}")

    @property
    def bin_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bins)

    def bin_at(self, xy_mm) -> str | None:
        """The bin whose floor a point lies over, or None."""
        for b in self.bins:
            if bool(b.contains(np.asarray(xy_mm, float)[:2])[0]):
                return b.name
        return None

    def on_table(self, xy_mm) -> bool:
        x0, x1, y0, y1 = self.table_mm
        x, y = float(xy_mm[0]), float(xy_mm[1])
        return x0 <= x <= x1 and y0 <= y <= y1

    def in_field_of_view(self, xy_mm) -> bool:
        x0, x1, y0, y1 = self.field_of_view_mm
        return x0 <= float(xy_mm[0]) <= x1 and y0 <= float(xy_mm[1]) <= y1

    def table_to_base(self, xyz_mm) -> np.ndarray:
        """Table-frame points (..., 3) -> robot base frame (the truth the calibration recovers)."""
        p = np.asarray(xyz_mm, float) - np.asarray(self.robot_base_mm)
        c, s = math.cos(self.robot_base_yaw_rad), math.sin(self.robot_base_yaw_rad)
        r = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        return p @ r.T

    def base_to_table(self, xyz_mm) -> np.ndarray:
        c, s = math.cos(self.robot_base_yaw_rad), math.sin(self.robot_base_yaw_rad)
        r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return np.asarray(xyz_mm, float) @ r.T + np.asarray(self.robot_base_mm)


def fibre_bins(layout: CellLayout) -> dict[str, str]:
    """Material (fibre) -> bin name: one bin per fibre of the sorting experiment."""
    return {b.name: b.name for b in layout.bins}
