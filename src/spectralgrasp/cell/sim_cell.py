"""The simulated cell in MuJoCo: table, bins, PRISM housing, textile pieces, the cup (and the arm).

World frame = the PRISM's table frame (cell/layout.py), in metres as MuJoCo wants; the API speaks mm.

Pieces are spawned from a TextileScene's ground truth: one free body per piece, a thin convex plate
(the hull of the part lying flat: the outline minus a folded corner) of the scene's fabric thickness
at the pose the scene gives (x, y, yaw; z from the stack below it), so a cluttered pile starts as the
scene drew it and settles under gravity. Areal density 150 g/m^2 (assumed: light/medium woven
fabric, 100-250 g/m^2). Thin plates, not flex: a 50 mm piece lifted by a 30 mm cup does sag at its
borders (Dini et al. 2009), but what decides a pick here (which ply the cup pulls, whether a
neighbour is dragged, where a released piece lands) needs the piece's outline and weight, not its
bending; rigid plates keep a 52-piece trial at a few seconds of computation.

Air: MuJoCo's ellipsoid fluid model (air density and viscosity) on every piece: a 0.4 g ply falls at
~1-2 m/s and flutters, rather than dropping like a stone or being flung by the cup's edge pull.

The cup is a body with a 30 mm cylinder that does not collide with the pieces (the air cushion
between face and ply is the force model's job); in "mocap" mode it is moved kinematically (the cup tests and
the fast loop tests), with an arm it is mounted on the arm's flange (cell.sim_robot). Its pull on the
pieces is cell.cup.cup_forces, applied every control period (`control_dt_s`, 100 Hz) as external
forces; a held piece is welded to the cup (one inactive weld per piece, armed with the relative pose
of the moment it touches the net).

Rendering is headless (MUJOCO_GL=egl, or osmesa) through mujoco.Renderer.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from spectralgrasp.cell.cup import CupForces, CupParams, PlateState, cup_forces, near_plates
from spectralgrasp.cell.layout import CellLayout
from spectralgrasp.errors import DeviceError
from spectralgrasp.world.scenes import TextilePiece, TextileScene

AREAL_DENSITY_KG_M2 = 0.150  # assumed, see the module docstring
FIBRE_RGBA = {  # render colours: black pieces of the sorting experiment get a tint per fibre so renders read
    "linen": (0.45, 0.38, 0.25),
    "wool": (0.42, 0.20, 0.20),
    "silk": (0.25, 0.30, 0.48),
    "acetate": (0.22, 0.40, 0.28),
}
DYE_RGB = {"black": 0.35, "white": 1.0, "blue": 0.8, "yellow": 0.9}


def _ensure_gl() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")


def _quat_yaw(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _rot2(p: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return p @ np.array([[c, s], [-s, c]])


def _flat_outline_local(piece: TextilePiece) -> np.ndarray:
    """The part of the piece lying flat (front polygon), in the piece's own frame (mm), convex hull."""
    from scipy.spatial import ConvexHull

    local = _rot2(piece.front_mm - (piece.x_mm, piece.y_mm), -piece.yaw_rad)
    hull = ConvexHull(local)
    return local[hull.vertices]


@dataclass(frozen=True)
class PieceState:
    sample_id: str
    xyz_mm: np.ndarray  # body centre (mid-plane), world = table frame
    yaw_rad: float
    tilt_rad: float  # angle of the plate's normal from vertical
    held: bool


def _box(name, pos, size, rgba, contype=1, extra=""):
    p = " ".join(f"{v:.5f}" for v in pos)
    s = " ".join(f"{v:.5f}" for v in size)
    c = " ".join(f"{v:.3f}" for v in rgba)
    return f'<geom name="{name}" type="box" pos="{p}" size="{s}" rgba="{c}" contype="{contype}" conaffinity="{contype}" {extra}/>'


def cell_mjcf(
    scene: TextileScene, layout: CellLayout, cup: CupParams, tool: str = "mocap", timestep_s: float = 0.002
) -> str:
    """The cell's MJCF without the arm. `tool="mocap"` adds a free-moving mocap cup and the cup's
    welds; `tool="arm"` leaves both to cell.sim_robot, which mounts the cup on the arm's tool."""
    mm = 1e-3
    x0, x1, y0, y1 = layout.table_mm
    t = layout.table_thickness_mm
    geoms = [
        _box(
            "table",
            ((x0 + x1) / 2 * mm, (y0 + y1) / 2 * mm, -t / 2 * mm),
            ((x1 - x0) / 2 * mm, (y1 - y0) / 2 * mm, t / 2 * mm),
            (0.55, 0.55, 0.55, 1),
            extra='friction="0.6 0.005 0.0001"',
        )
    ]
    # pick-area outline (visual only)
    ax0, ax1, ay0, ay1 = layout.pick_area_mm
    for k, (cx, cy, hx, hy) in enumerate(
        (
            ((ax0 + ax1) / 2, ay0, (ax1 - ax0) / 2, 1.5),
            ((ax0 + ax1) / 2, ay1, (ax1 - ax0) / 2, 1.5),
            (ax0, (ay0 + ay1) / 2, 1.5, (ay1 - ay0) / 2),
            (ax1, (ay0 + ay1) / 2, 1.5, (ay1 - ay0) / 2),
        )
    ):
        geoms.append(
            _box(
                f"area{k}",
                (cx * mm, cy * mm, 0.0001),
                (hx * mm, hy * mm, 0.0001),
                (0.2, 0.3, 0.9, 1),
                contype=0,
                extra='group="1"',
            )
        )
    for b in layout.bins:
        bx, by = b.centre_mm
        hx, hy = b.size_mm[0] / 2, b.size_mm[1] / 2
        w, hh = b.wall_thickness_mm / 2, b.wall_height_mm / 2
        col = (0.15, 0.55, 0.2, 1)
        geoms += [
            _box(f"bin_{b.name}_floor", (bx * mm, by * mm, 0.001), (hx * mm, hy * mm, 0.001), (0.75, 0.8, 0.75, 1)),
            _box(f"bin_{b.name}_w0", ((bx - hx + w) * mm, by * mm, hh * mm), (w * mm, hy * mm, hh * mm), col),
            _box(f"bin_{b.name}_w1", ((bx + hx - w) * mm, by * mm, hh * mm), (w * mm, hy * mm, hh * mm), col),
            _box(f"bin_{b.name}_w2", (bx * mm, (by - hy + w) * mm, hh * mm), (hx * mm, w * mm, hh * mm), col),
            _box(f"bin_{b.name}_w3", (bx * mm, (by + hy - w) * mm, hh * mm), (hx * mm, w * mm, hh * mm), col),
        ]
    hx, hy, hz = (v / 2 for v in layout.prism_housing_size_mm)
    geoms.append(
        _box(
            "prism_housing",
            (0.0, 0.0, (layout.prism_height_mm + hz) * mm),
            (hx * mm, hy * mm, hz * mm),
            (0.2, 0.2, 0.22, 0.6),
            contype=0,
        )
    )
    half = scene.config.fabric_thickness_mm / 2
    assets, bodies, welds = [], [], []
    density = AREAL_DENSITY_KG_M2 / (2 * half * mm)
    for p in scene.pieces:
        poly = _flat_outline_local(p)
        verts = (
            np.concatenate(
                [np.column_stack([poly, np.full(len(poly), -half)]), np.column_stack([poly, np.full(len(poly), half)])]
            )
            * mm
        )
        assets.append(f'<mesh name="m_{p.sample_id}" vertex="{" ".join(f"{v:.6f}" for v in verts.ravel())}"/>')
        base = FIBRE_RGBA.get(p.fibre, (0.5, 0.5, 0.5))
        k = DYE_RGB.get(p.dye, 0.7)
        rgba = " ".join(f"{min(v * k * 1.6, 1.0):.3f}" for v in base) + " 1"
        pos = f"{p.x_mm * mm:.6f} {p.y_mm * mm:.6f} {(p.z_mm + half) * mm:.6f}"
        q = " ".join(f"{v:.6f}" for v in _quat_yaw(p.yaw_rad))
        bodies.append(
            f'<body name="p_{p.sample_id}" pos="{pos}" quat="{q}"><freejoint/>'
            f'<geom name="g_{p.sample_id}" type="mesh" mesh="m_{p.sample_id}" density="{density:.1f}" rgba="{rgba}" '
            f'friction="0.8 0.005 0.0001" condim="4" solref="0.004 1" fluidshape="ellipsoid"/></body>'
        )
        welds.append(
            f'<weld name="w_{p.sample_id}" body1="cup" body2="p_{p.sample_id}" active="false" solref="0.004 1"/>'
        )
    cup_body = ""
    if tool == "mocap":
        rx, ry = layout.ready_xy_mm
        cup_body = (
            f'<body name="cup" mocap="true" pos="{rx * mm} {ry * mm} {layout.transit_height_mm * mm}">'
            + cup_geoms(cup)
            + "</body>"
        )
    return f"""<mujoco model="spectralgrasp_cell">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep_s}" integrator="implicitfast" gravity="0 0 -9.81" density="1.204" viscosity="1.8e-5"/>
  <visual><global offwidth="1280" offheight="960"/><quality shadowsize="2048"/></visual>
  <asset>{"".join(assets)}</asset>
  <worldbody>
    <light pos="0.2 0.6 1.4" dir="-0.1 -0.4 -1" diffuse="0.7 0.7 0.7"/>
    <light pos="-0.4 -0.6 1.4" dir="0.2 0.4 -1" diffuse="0.4 0.4 0.4"/>
    <camera name="overview" pos="0.75 -0.95 0.95" xyaxes="0.78 0.62 0 -0.33 0.42 0.85"/>
    <camera name="top" pos="-0.11 0.0 2.6" xyaxes="0 -1 0 1 0 0" fovy="24"/>
    {"".join(geoms)}
    {"".join(bodies)}
    {cup_body}
  </worldbody>
  {"<equality>" + "".join(welds) + "</equality>" if tool == "mocap" else ""}
</mujoco>"""


def cup_geoms(cup: CupParams) -> str:
    """The cup's geoms in its body frame: origin at the face centre, body going up (+z)."""
    r, h = cup.radius_mm * 1e-3, cup.body_height_mm * 1e-3
    return (
        f'<geom name="cup_body" type="cylinder" size="{r:.4f} {h / 2:.4f}" pos="0 0 {h / 2:.4f}" rgba="0.8 0.8 0.85 1" '
        f'contype="2" conaffinity="2" mass="0.05"/>'
        f'<site name="cup_face" pos="0 0 0" size="0.002"/>'
    )


class SimCell:
    """A MuJoCo cell built from a TextileScene; steps physics with the cup's forces.

    `tool="mocap"`: the cup is moved by `move_cup_to` (kinematic). With an arm the cup body comes
    from the arm model (cell.sim_robot builds that spec and passes it as `model`).
    """

    def __init__(
        self,
        scene: TextileScene,
        layout: CellLayout | None = None,
        cup: CupParams | None = None,
        tool: str = "mocap",
        control_dt_s: float = 0.01,
        model: Any = None,
    ):
        import mujoco

        self.layout = layout or CellLayout()
        self.cup_params = cup or CupParams()
        self.scene0 = scene
        self.tool = tool
        if model is None:
            model = mujoco.MjModel.from_xml_string(cell_mjcf(scene, self.layout, self.cup_params, tool))
        # Resting pieces sleep (MuJoCo islands): a table of 52 still plies then costs almost nothing;
        # contacts with moving bodies and the cup's applied forces wake them.
        model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
        self.model = model
        self.data = mujoco.MjData(model)
        self.control_dt_s = control_dt_s
        self.n_substeps = max(1, int(round(control_dt_s / model.opt.timestep)))
        self.sample_ids = tuple(p.sample_id for p in scene.pieces)
        self._pieces = {p.sample_id: p for p in scene.pieces}
        self._body = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"p_{s}") for s in self.sample_ids])
        self._weld = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"w_{s}") for s in self.sample_ids]
        )
        self._cup_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "cup")
        self._cup_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "cup_face")
        if self._cup_body < 0 or self._cup_site < 0:
            raise DeviceError(
                "sim cell",
                "the model has no 'cup' body with a 'cup_face' site",
                "build it with cell_mjcf or attach cup_geoms",
            )
        self._polys = [_flat_outline_local(p) for p in scene.pieces]
        self._radii = [float(np.hypot(*pl.T).max()) for pl in self._polys]
        self._radii_arr = np.array(self._radii)
        self._weight_n = model.body_mass[self._body] * 9.81
        self._half = scene.config.fabric_thickness_mm / 2
        self.suction_on = False
        self.held: set[int] = set()
        self.last_forces: CupForces | None = None
        self.tool_path_mm: list[np.ndarray] = []  # cup face positions, one per control period (for the report)
        mujoco.mj_forward(model, self.data)
        self._renderers: dict[tuple[int, int], Any] = {}

    # -- time -------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def cup_face_mm(self) -> np.ndarray:
        return self.data.site_xpos[self._cup_site] * 1e3

    def move_cup_to(self, xyz_mm) -> None:
        """Mocap tool only: put the cup face at a point (applied at the next step)."""
        if self.tool != "mocap":
            raise DeviceError(
                "sim cell", "move_cup_to drives the mocap cup only", "drive the arm through cell.sim_robot"
            )
        mid = self.model.body_mocapid[self._cup_body]
        self.data.mocap_pos[mid] = np.asarray(xyz_mm, float) * 1e-3

    def control_step(self) -> None:
        """One control period: cup forces from the current state, then the physics substeps."""
        import mujoco

        for _ in range(self.n_substeps):
            self._apply_cup()  # every physics step: a light ply crosses the last millimetres in one step
            mujoco.mj_step(self.model, self.data)
        self.tool_path_mm.append(self.cup_face_mm().copy())

    def settle(self, seconds: float = 0.5) -> None:
        for _ in range(max(1, int(round(seconds / self.control_dt_s)))):
            self.control_step()

    # -- the cup ----------------------------------------------------------------------------------
    def set_suction(self, on: bool) -> None:
        import mujoco

        self.suction_on = bool(on)
        if not on:
            for i in self.held:
                self.data.eq_active[self._weld[i]] = 0
                # a piece carried by a still arm sleeps with it (MuJoCo islands): wake it, or it
                # would hang in the air where the weld let it go
                self.data.tree_asleep[self.model.body_treeid[self._body[i]]] = -mujoco.mjMINAWAKE
            self.held.clear()
            self.data.xfrc_applied[self._body] = 0.0

    def _plates(self, which) -> list[PlateState]:
        out = []
        for i in which:
            b = self._body[i]
            out.append(
                PlateState(
                    i,
                    self.data.xpos[b] * 1e3,
                    self.data.xmat[b].reshape(3, 3),
                    self._polys[i],
                    self._half,
                    self._radii[i],
                )
            )
        return out

    def _apply_cup(self) -> None:
        self.data.xfrc_applied[self._body] = 0.0
        if not self.suction_on:
            self.last_forces = None
            return
        face = self.cup_face_mm()
        near = near_plates(self.cup_params, face, self.data.xpos[self._body] * 1e3, self._radii_arr, self.held)
        if all(int(i) in self.held for i in near):
            self.last_forces = None  # only what the cup already holds (the weld carries it)
            return
        f = cup_forces(self.cup_params, face, self._plates(near), self.held)
        self.last_forces = f
        for i, force in f.force_n.items():
            if i in self.held:
                continue
            b = self._body[i]
            com = self.data.xipos[b]
            at = f.point_mm[i] * 1e-3
            self.data.xfrc_applied[b, 2] = force
            self.data.xfrc_applied[b, 3:6] = np.cross(at - com, np.array([0.0, 0.0, force]))
            cp = self.cup_params
            if f.gap_mm[i] <= cp.hold_gap_mm and f.top_area_fraction[i] >= cp.hold_area_fraction:
                self._hold(i, snap=True)
            elif self.held and f.area_fraction[i] >= cp.hold_area_fraction:
                # a ply pressed against a held one: held too if the pull through it beats its weight
                stack = cp.hold_gap_mm + 2 * self._half * len(self.held) + 0.3
                if f.gap_mm[i] <= stack and force >= 1.5 * self._weight_n[i]:
                    self._hold(i, snap=False)

    def _hold(self, i: int, snap: bool = True) -> None:
        """Weld piece i to the cup: at its present tilt and offset, resting on the net if `snap`."""
        import mujoco

        b, c = self._body[i], self._cup_body
        # relpose: body2's pose in body1's frame (MuJoCo weld eq_data[3:10])
        pc, qc = self.data.xpos[c], self.data.xquat[c]
        pb, qb = self.data.xpos[b], self.data.xquat[b]
        qc_inv = np.zeros(4)
        mujoco.mju_negQuat(qc_inv, qc)
        rel_p = np.zeros(3)
        mujoco.mju_rotVecQuat(rel_p, pb - pc, qc_inv)
        rel_q = np.zeros(4)
        mujoco.mju_mulQuat(rel_q, qc_inv, qb)
        # on the net: the part of the ply under the cup's centre touches the face (no overshoot)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, rel_q)
        n = rot.reshape(3, 3)[:, 2]
        if snap:
            rel_p[2] = -(self._half * 1e-3) / max(abs(n[2]), 0.2) - (n[0] * rel_p[0] + n[1] * rel_p[1]) / n[2]
        e = self._weld[i]
        self.model.eq_data[e, 0:3] = 0.0  # anchor at body2's origin
        self.model.eq_data[e, 3:6] = rel_p
        self.model.eq_data[e, 6:10] = rel_q
        self.model.eq_data[e, 10] = 1.0
        self.data.eq_active[e] = 1
        self.data.xfrc_applied[b] = 0.0
        self.held.add(i)

    def part_present(self) -> bool:
        """The cup's part-present pressure switch: something rests on the net (sim: a weld is active)."""
        return bool(self.held)

    def held_ids(self) -> tuple[str, ...]:
        return tuple(self.sample_ids[i] for i in sorted(self.held))

    # -- state ------------------------------------------------------------------------------------
    def piece_states(self) -> list[PieceState]:
        out = []
        for i, b in enumerate(self._body):
            r = self.data.xmat[b].reshape(3, 3)
            yaw = math.atan2(r[1, 0], r[0, 0])
            tilt = math.acos(max(-1.0, min(1.0, float(r[2, 2]))))
            out.append(PieceState(self.sample_ids[i], self.data.xpos[b] * 1e3, yaw, tilt, i in self.held))
        return out

    def piece_state(self, sample_id: str) -> PieceState:
        return self.piece_states()[self.sample_ids.index(sample_id)]

    def where(self, sample_id: str) -> str:
        """'held', 'bin:<name>', 'table' (inside the pick area), 'table_outside_area', 'floor', 'moving'."""
        s = self.piece_state(sample_id)
        if s.held:
            return "held"
        x, y, z = s.xyz_mm
        b = self.layout.bin_at((x, y))
        if b is not None and z < self.layout.bin(b).wall_height_mm:
            return f"bin:{b}"
        if z < -1.0 or not self.layout.on_table((x, y)):
            return "floor"
        if z > 20.0:
            return "moving"
        ax0, ax1, ay0, ay1 = self.layout.pick_area_mm
        if ax0 - 15 <= x <= ax1 + 15 and ay0 - 15 <= y <= ay1 + 15:
            return "table"
        return "table_outside_area"

    def current_scene(self) -> TextileScene:
        """The pieces still lying in the pick area, as a TextileScene at their simulated poses.

        This is what the next scan images, so verification by the next scan sees what physics did:
        moved pieces are re-rendered where they lie, taken pieces are gone. Stacking order follows
        the simulated heights.
        """
        keep = []
        for s in self.piece_states():
            if self.where(s.sample_id) != "table":
                continue
            keep.append(s)
        keep.sort(key=lambda s: s.xyz_mm[2])
        order = {sid: k for k, sid in enumerate(self.sample_ids)}
        pieces = []
        for new_id, s in enumerate(keep):
            p = self._pieces[s.sample_id]
            d_yaw = s.yaw_rad - p.yaw_rad
            c0 = np.array([p.x_mm, p.y_mm])
            c1 = s.xyz_mm[:2]

            def move(poly: np.ndarray) -> np.ndarray:
                return poly if poly.shape[0] == 0 else _rot2(poly - c0, d_yaw) + c1

            pieces.append(
                dataclasses.replace(
                    p,
                    instance_id=new_id,
                    x_mm=float(c1[0]),
                    y_mm=float(c1[1]),
                    z_mm=0.0,
                    yaw_rad=float(s.yaw_rad),
                    layer=new_id,
                    footprint_mm=move(p.footprint_mm),
                    front_mm=move(p.front_mm),
                    back_mm=move(p.back_mm),
                    fold_line_mm=None if p.fold_line_mm is None else move(p.fold_line_mm),
                )
            )
        wr = self.scene0._wrinkles[[order[s.sample_id] for s in keep]] if keep else self.scene0._wrinkles[:0]
        return TextileScene(
            pieces, self.scene0.samples, self.scene0.config, wr, seed=self.scene0.seed, layout=self.scene0.layout
        )

    # -- pictures ---------------------------------------------------------------------------------
    def render(self, camera: str = "overview", width: int = 640, height: int = 480) -> np.ndarray:
        """uint8 (H, W, 3) picture from a named camera (headless)."""
        _ensure_gl()
        import mujoco

        key = (width, height)
        r = self._renderers.get(key)
        if r is None:
            r = mujoco.Renderer(self.model, height, width)
            self._renderers[key] = r
        r.update_scene(self.data, camera=camera)
        return r.render().copy()

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()


class SimSuctionCup:
    """devices.protocols.SuctionCup for the simulated cell: the valve switches the cup's pull.

    `is_active` reads the valve state back from the cell (the sim's "coil"); `part_present` is the
    cup's pressure switch (a piece rests on the net).
    """

    in_process = True  # no I/O: cell.safety calls it directly, without a timeout thread

    def __init__(self, cell: SimCell):
        self._cell = cell
        self._connected = False

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        if self._connected:
            self._cell.set_suction(False)
        self._connected = False

    def _check(self) -> None:
        if not self._connected:
            raise DeviceError("simulated suction cup", "not connected", "call connect() first")

    def activate(self) -> None:
        self._check()
        self._cell.set_suction(True)

    def release(self) -> None:
        self._check()
        self._cell.set_suction(False)

    def is_active(self) -> bool:
        return self._cell.suction_on

    def part_present(self) -> bool:
        return self._cell.part_present()


def scene_with_poses(scene: TextileScene, poses: dict[str, tuple[float, float, float]]) -> TextileScene:
    """The scene with some pieces moved to (x_mm, y_mm, yaw_rad) (tests and hand-made layouts)."""
    pieces = []
    for p in scene.pieces:
        if p.sample_id not in poses:
            pieces.append(p)
            continue
        x, y, yaw = poses[p.sample_id]
        c0, d = np.array([p.x_mm, p.y_mm]), yaw - p.yaw_rad

        def move(poly: np.ndarray) -> np.ndarray:
            return poly if poly.shape[0] == 0 else _rot2(poly - c0, d) + (x, y)

        pieces.append(
            dataclasses.replace(
                p,
                x_mm=x,
                y_mm=y,
                z_mm=0.0,
                yaw_rad=yaw,
                footprint_mm=move(p.footprint_mm),
                front_mm=move(p.front_mm),
                back_mm=move(p.back_mm),
                fold_line_mm=None if p.fold_line_mm is None else move(p.fold_line_mm),
            )
        )
    return TextileScene(pieces, scene.samples, scene.config, scene._wrinkles, seed=scene.seed, layout=scene.layout)
