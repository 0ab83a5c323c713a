"""One pick as the cell executes it: waypoints, and the kinematic-tool executor.

The pick (the paper's "sparse trajectory ... using predefined intermediate waypoints"):
above the target at transit height -> down to `approach_mm` -> cup on -> slow descent towards the
stand-off `standoff_mm` above the table that stops as soon as the cup's part-present switch reports
a held piece (gradual descent separates plies: doi 10.1177/15589250241260839; pressing a held ply
down onto the pile would pull the ply under it through the porous cloth), dwell -> lift to transit height -> over the bin -> cup off, dwell while the piece falls ->
stay there (out of the PRISM's field of view, so the next scan can run while the arm waits).

`PickExecutor` is what the loop calls. Two implementations:
* `KinematicToolExecutor` (here): the cup alone, moved kinematically (MuJoCo mocap) along straight
  segments with trapezoidal speed profiles. No arm: for the cup and loop tests, and labelled so.
* `ArmExecutor` (cell.arm_executor): the 6-axis arm tracking the motion package's LQT trajectory
  through the Robot interface (the simulated arm or a real controller) and the SuctionCup one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from spectralgrasp.cell.layout import CellLayout


@dataclass(frozen=True)
class PickSettings:
    approach_mm: float = 20.0  # end of the fast descent, above the table
    standoff_mm: float = 3.0  # cup face above the table top at suction on (the piece is 0.5 mm thick)
    suction_dwell_s: float = 0.15  # at the end of the descent: the piece settles on the net
    release_dwell_s: float = 0.4  # cup off over the bin: the piece falls 150 mm in ~0.2 s
    release_height_mm: float | None = None  # None: release at transit height


@dataclass(frozen=True)
class Waypoint:
    xyz_mm: tuple[float, float, float]  # cup face, table frame
    kind: str  # "move", "descend" (slow), "suction_on", "suction_off", "dwell"
    dwell_s: float = 0.0


def pick_waypoints(
    layout: CellLayout, pick_xy_mm: tuple[float, float], bin_name: str, settings: PickSettings = PickSettings()
) -> list[Waypoint]:
    x, y = pick_xy_mm
    zt = layout.transit_height_mm
    bx, by = layout.bin(bin_name).centre_mm
    zr = settings.release_height_mm if settings.release_height_mm is not None else zt
    return [
        Waypoint((x, y, zt), "move"),
        Waypoint((x, y, settings.approach_mm), "move"),
        Waypoint((x, y, settings.approach_mm), "suction_on"),
        Waypoint((x, y, settings.standoff_mm), "descend"),
        Waypoint((x, y, settings.standoff_mm), "dwell", settings.suction_dwell_s),
        Waypoint((x, y, zt), "move"),
        Waypoint((bx, by, zt), "move"),
        Waypoint((bx, by, zr), "move"),
        Waypoint((bx, by, zr), "suction_off", settings.release_dwell_s),
    ]


@dataclass
class PickExecution:
    ok: bool
    reason: str  # "" when ok; why not ("unreachable: ...")
    duration_s: float = 0.0  # simulated time the pick took
    fov_exit_s: float | None = None  # time from the start when the tool left the field of view with suction on
    carried: tuple[str, ...] = ()  # pieces held by the cup at the top of the lift (simulation truth)
    tracking_error_mm: float = 0.0  # max distance commanded vs actual cup face
    path_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


class PickExecutor(Protocol):
    name: str

    def execute(
        self, cell, pick_xy_mm: tuple[float, float], bin_name: str, on_fov_exit: Callable[[], None] | None = None
    ) -> PickExecution: ...


def trapezoid(distance: float, v_max: float, a_max: float, dt: float) -> np.ndarray:
    """Fractions s(t) in [0, 1] of a rest-to-rest trapezoidal move sampled every dt (last = 1)."""
    if distance <= 1e-9:
        return np.ones(1)
    t_acc = v_max / a_max
    if a_max * t_acc**2 >= distance:  # triangular
        t_acc = math.sqrt(distance / a_max)
        v_max = a_max * t_acc
    t_flat = max(distance - a_max * t_acc**2, 0.0) / v_max
    total = 2 * t_acc + t_flat
    t = np.arange(1, int(math.ceil(total / dt)) + 1) * dt
    t = np.minimum(t, total)
    s = np.where(
        t < t_acc,
        0.5 * a_max * t**2,
        np.where(
            t < t_acc + t_flat, 0.5 * a_max * t_acc**2 + v_max * (t - t_acc), distance - 0.5 * a_max * (total - t) ** 2
        ),
    )
    return s / distance


@dataclass
class KinematicToolExecutor:
    """The cup moved kinematically along the waypoints (no arm). Tests and cup studies only."""

    layout: CellLayout
    settings: PickSettings = PickSettings()
    speed_mm_s: float = 800.0
    accel_mm_s2: float = 4000.0
    descend_speed_mm_s: float = 40.0
    name: str = "kinematic cup (no arm)"

    def execute(self, cell, pick_xy_mm, bin_name, on_fov_exit=None) -> PickExecution:
        t0 = cell.time_s
        path = []
        fov_exit = None
        carried: tuple[str, ...] = ()
        dt = cell.control_dt_s
        for wp in pick_waypoints(self.layout, pick_xy_mm, bin_name, self.settings):
            if wp.kind in ("suction_on", "suction_off", "dwell"):
                if wp.kind != "dwell":
                    cell.set_suction(wp.kind == "suction_on")
                for _ in range(int(round(wp.dwell_s / dt))):
                    cell.control_step()
                continue
            a = cell.cup_face_mm().copy() if not path else path[-1]
            b = np.asarray(wp.xyz_mm, float)
            v = self.descend_speed_mm_s if wp.kind == "descend" else self.speed_mm_s
            for s in trapezoid(float(np.linalg.norm(b - a)), v, self.accel_mm_s2, dt):
                p = a + s * (b - a)
                cell.move_cup_to(p)
                cell.control_step()
                path.append(p)
                if wp.kind == "descend" and cell.part_present():
                    break  # the top ply is on the net: stop descending
                if cell.suction_on and fov_exit is None and not self.layout.in_field_of_view(p):
                    fov_exit = cell.time_s - t0
                    if on_fov_exit is not None:
                        on_fov_exit()
            if wp.kind == "move" and b[2] >= self.layout.transit_height_mm - 1e-6 and cell.suction_on and not carried:
                carried = cell.held_ids()
        return PickExecution(True, "", cell.time_s - t0, fov_exit, carried, 0.0, np.asarray(path))
