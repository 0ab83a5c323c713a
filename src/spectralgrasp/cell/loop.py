"""The sorting loop: the paper's Algorithm 1, improved, with every piece accounted for.

Algorithm 1 scans once, then picks every object it found before scanning again. Here:

1. scan -> perceive -> decide ONE pick (the decider picks the safest piece: uncovered, cup fits);
2. pick -> place (cell.pick: waypoints, cup on/off);
3. verify by the next scan: the next scan starts as soon as the arm, carrying the piece, leaves the
   PRISM's field of view (the arm's transit to the bin, the release and the wait overlap the
   sweep); the next perception tells whether the piece is gone from the pick point;
4. a piece still there is retried at most `max_attempts` times at that spot, then left out;
5. stop when perception sees nothing, or nothing it sees is pickable (abstained, covered, no cup
   footprint, retries used up, unreachable), or after `max_cycles`.

The loop decides only from what perception reports. The simulation's truth is used for the
bookkeeping alone (what each pick really carried, where each piece ended): every piece ends with
one outcome — in its material's bin (success), or a failure with its cause:
`misclassified` (taken as the wrong material into a wrong bin), `double_pick` (carried along with
another piece into a bin not its own), `dropped` (lost: on the floor, outside the pick area, or
still moving), `unreachable` (left where the arm could not reach), `abstained` (left, perception gave
it no label), `missed` (left on the table: the cup did not take it, or it was never pickable).

Time is simulated time: the scan's sweep time (the simulated PRISM's clock, or `scan_time_s` when the
loop runs without a scanner), perception's wall time on this machine (or `perceive_time_s`), and the
arm's motion in the physics.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from spectralgrasp.cell.oracle import fibre_of
from spectralgrasp.cell.pick import PickExecution, PickExecutor
from spectralgrasp.errors import MotionError, SpectralGraspError
from spectralgrasp.perception.decide import cell_rules, decide
from spectralgrasp.perception.types import DetectedObject, PickDecision
from spectralgrasp.world.scenes import TextileScene

FAILURE_CAUSES = ("misclassified", "missed", "double_pick", "dropped", "unreachable", "abstained")


@dataclass(frozen=True)
class LoopConfig:
    max_attempts: int = 3  # per spot: a piece still there after this many picks is left
    max_cycles: int | None = None  # None: 3 x pieces + 5
    retry_radius_mm: float = 15.0  # a new pick this close to a failed one is a retry of it
    verify_radius_mm: float = 20.0  # an object of the same label this close to the last pick point: "still there"
    settle_s: float = 0.3  # physics after the release before the bookkeeping
    # Without a scanner: the simulated PRISM's scene sweep on the default rig and VNIR camera with the
    # session's references reused (devices.sim_prism.simulate_scan: 2.37 s of simulated time, 898 frames).
    scan_time_s: float = 2.4
    perceive_time_s: float | None = None  # None: the perceiver's measured wall time


@dataclass
class ScanFeed:
    """What the last scan saw: the cube (None without a scanner) and the scene it imaged."""

    scene: TextileScene | None = None
    cube: Any = None


Scanner = Callable[[TextileScene], tuple[Any, float]]  # scene -> (cube, simulated sweep time)
Perceiver = Callable[..., tuple[list[DetectedObject], PickDecision]]  # (cube, excluded_xy_mm=...) -> ...


@dataclass
class PickRecord:
    cycle: int
    object_id: int | None
    label: str | None
    bin_name: str | None
    suction_xy_mm: tuple[float, float] | None
    target_sample: str | None  # truth: the top piece under the suction point at scan time
    carried: tuple[str, ...] = ()  # truth: what the cup held at the top of the lift
    ok: bool = True
    reason: str = ""
    verified: str = ""  # by the next scan: "gone" or "still there"
    start_s: float = 0.0
    duration_s: float = 0.0
    tracking_error_mm: float = 0.0
    path_mm: np.ndarray | None = None


@dataclass
class PieceOutcome:
    sample_id: str
    fibre: str
    where: str  # "bin:<name>", "table", "floor", ...
    success: bool
    cause: str | None  # one of FAILURE_CAUSES when not success
    detail: str
    attempts: int


@dataclass
class SortingResult:
    pieces: list[PieceOutcome]
    picks: list[PickRecord]
    stop_reason: str
    sim_time_s: float
    wall_time_s: float
    scans: int
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def n_success(self) -> int:
        return sum(p.success for p in self.pieces)

    def failures(self) -> dict[str, int]:
        out = {c: 0 for c in FAILURE_CAUSES}
        for p in self.pieces:
            if not p.success:
                out[p.cause] += 1
        return out

    @property
    def accounted_for(self) -> bool:
        return self.n_success + sum(self.failures().values()) == len(self.pieces) and all(
            p.success or p.cause in FAILURE_CAUSES for p in self.pieces
        )

    @property
    def picks_per_hour(self) -> float:
        n = sum(1 for r in self.picks if r.ok)
        return 3600.0 * n / self.sim_time_s if self.sim_time_s > 0 else 0.0


def _top_piece_at(scene: TextileScene, xy: tuple[float, float]) -> str | None:
    s = int(scene.surface_index(np.array([xy[0]]), np.array([xy[1]]))[0])
    return None if s < 0 else scene.pieces[s // 2].sample_id


def _near(objects: Sequence[DetectedObject], xy: tuple[float, float], r: float, label: str | None = None) -> bool:
    for o in objects:
        if label is not None and o.label != label:
            continue
        pts = [o.centroid_mm] + [s.xy_mm for s in o.suction]
        if any(math.hypot(p[0] - xy[0], p[1] - xy[1]) < r for p in pts):
            return True
    return False


def run_sorting(
    cell,
    perceiver: Perceiver,
    executor: PickExecutor,
    bins: dict[str, str],
    scanner: Scanner | None = None,
    feed: ScanFeed | None = None,
    config: LoopConfig = LoopConfig(),
    on_cycle: Callable[[dict], None] | None = None,
    recorder=None,
    safety=None,
) -> SortingResult:
    """Sort the pieces on the cell's table (see the module docstring); `bins`: fibre -> bin name.

    `recorder` (records.writer.RunRecorder): gets every scan, decision, pick, fault and the end.
    `safety` (cell.safety.Safety): a device or motion error in a scan or a pick goes to its safe
    state procedure; the loop resumes if it says so, else stops with the cause (every piece is
    still accounted for). Without it such errors propagate.
    """
    wall0 = time.perf_counter()
    feed = feed if feed is not None else ScanFeed()
    n0 = len(cell.sample_ids)
    max_cycles = config.max_cycles if config.max_cycles is not None else 3 * n0 + 5
    clock = 0.0
    timings = {"scan_s": 0.0, "perceive_s": 0.0, "pick_s": 0.0}
    picks: list[PickRecord] = []
    failed_spots: list[list[Any]] = []  # [xy, attempts]
    excluded: list[tuple[float, float]] = []
    unreachable_spots: list[tuple[float, float]] = []
    scans = 0
    halted: list[str] = []  # a fault the safety procedure did not resume from

    def fault(e: SpectralGraspError, during: str, at_s: float) -> dict:
        f = safety.on_fault(e, during, at_s)
        if recorder is not None:
            recorder.on_fault(f)
        if not f["resumed"]:
            halted.append(f"fault ({f['cause']}) during {during}: {f['error']}")
        return f

    def scan(scene: TextileScene) -> float:
        nonlocal scans
        scans += 1
        feed.scene = scene
        t_sweep = config.scan_time_s
        feed.cube = None
        while scanner is not None:
            t = time.perf_counter()
            try:
                feed.cube, t_sweep = scanner(scene)
                break
            except SpectralGraspError as e:
                if safety is None:
                    raise
                if not fault(e, f"scan {scans}", clock)["resumed"]:
                    break
            finally:
                timings["scan_s"] += time.perf_counter() - t
        if recorder is not None and not halted:
            recorder.on_scan(scans, clock, t_sweep, feed)
        return t_sweep

    clock += scan(cell.current_scene())
    last_objects: list[DetectedObject] = []
    last_decision: PickDecision | None = None
    stop = f"cycle limit {max_cycles}"
    for cycle in range(max_cycles):
        if halted:
            stop = halted[0]
            break
        t = time.perf_counter()
        objects, decision = perceiver(feed.cube, excluded_xy_mm=tuple(excluded + unreachable_spots))
        t_perc = time.perf_counter() - t
        timings["perceive_s"] += t_perc
        clock += config.perceive_time_s if config.perceive_time_s is not None else t_perc
        last_objects, last_decision = objects, decision
        # verify the previous pick by this scan
        if picks and picks[-1].ok and picks[-1].suction_xy_mm is not None and not picks[-1].verified:
            prev = picks[-1]
            still = _near(objects, prev.suction_xy_mm, config.verify_radius_mm, prev.label)
            prev.verified = "still there" if still else "gone"
            if recorder is not None:
                recorder.on_verified(prev)
            if still:
                spot = next(
                    (
                        s
                        for s in failed_spots
                        if math.hypot(s[0][0] - prev.suction_xy_mm[0], s[0][1] - prev.suction_xy_mm[1])
                        < config.retry_radius_mm
                    ),
                    None,
                )
                if spot is None:
                    spot = [prev.suction_xy_mm, 0]
                    failed_spots.append(spot)
                spot[1] += 1
                if spot[1] >= config.max_attempts:
                    excluded.append(tuple(spot[0]))
        if decision.suction_xy_mm is not None and any(
            math.hypot(decision.suction_xy_mm[0] - x, decision.suction_xy_mm[1] - y) < config.retry_radius_mm
            for x, y in excluded + unreachable_spots
        ):
            # this scan just used up the retries at the chosen spot: the loop's own rule picks again
            decision = decide(
                objects,
                cell_rules(bins),
                cup_radius_mm=cell.cup_params.radius_mm,
                excluded_xy_mm=tuple(excluded + unreachable_spots),
            )
        if recorder is not None:
            recorder.on_decision(cycle, clock, objects, decision)
        if decision.object_id is None or decision.suction_xy_mm is None:
            stop = decision.reason or "nothing to pick"
            break
        rec = PickRecord(
            cycle,
            decision.object_id,
            decision.label,
            decision.bin_name,
            tuple(decision.suction_xy_mm),
            _top_piece_at(feed.scene, decision.suction_xy_mm),
            start_s=clock,
        )
        snapshot: dict[str, Any] = {}

        def on_exit() -> None:
            snapshot["scene"] = cell.current_scene()

        t = time.perf_counter()
        t_cell = cell.time_s
        fault_here = None
        try:
            ex = executor.execute(cell, rec.suction_xy_mm, decision.bin_name, on_exit)
            cell.settle(config.settle_s)
            if safety is not None and not ex.ok and ex.duration_s > 0:
                # the pick stopped after the arm moved (e.g. no IK for the place): the arm is not parked
                raise MotionError(f"pick stopped after the arm moved: {ex.reason}")
        except SpectralGraspError as e:
            if safety is None:
                raise
            fault_here = fault(e, f"pick {cycle}", clock + cell.time_s - t_cell)
            ex = PickExecution(False, f"fault ({fault_here['cause']}): {fault_here['error']}", cell.time_s - t_cell)
        timings["pick_s"] += time.perf_counter() - t
        rec.ok, rec.reason, rec.carried = ex.ok, ex.reason, ex.carried
        rec.duration_s, rec.tracking_error_mm, rec.path_mm = ex.duration_s, ex.tracking_error_mm, ex.path_mm
        picks.append(rec)
        if recorder is not None:
            recorder.on_pick(rec)
        if fault_here is not None:
            clock += ex.duration_s
            if fault_here["resumed"]:
                clock += scan(cell.current_scene())  # the table as the fault left it
            continue
        if not ex.ok:
            unreachable_spots.append(rec.suction_xy_mm)
            continue  # nothing moved: decide again on the same scan
        arm_s = ex.duration_s + config.settle_s
        if ex.fov_exit_s is not None:
            t_scan = scan(snapshot["scene"])
            clock += max(arm_s, ex.fov_exit_s + t_scan)  # the sweep ran while the arm was out of view
        else:
            clock += arm_s
            clock += scan(cell.current_scene())
        if on_cycle is not None:
            on_cycle({"cycle": cycle, "pick": rec, "clock_s": clock})
    cell.settle(config.settle_s)
    pieces = _account(cell, picks, bins, last_objects, feed, unreachable_spots, last_decision)
    result = SortingResult(
        pieces, picks, stop, clock, time.perf_counter() - wall0, scans, {k: round(v, 3) for k, v in timings.items()}
    )
    if recorder is not None:
        recorder.on_end(result)
    return result


def _account(
    cell,
    picks: list[PickRecord],
    bins: dict[str, str],
    last_objects: Sequence[DetectedObject],
    feed: ScanFeed,
    unreachable_spots: Sequence[tuple[float, float]],
    last_decision: PickDecision | None = None,
) -> list[PieceOutcome]:
    fibre = {p.sample_id: p.fibre for p in cell.scene0.pieces}
    attempts = {s: 0 for s in cell.sample_ids}
    last_carrier: dict[str, PickRecord] = {}
    for r in picks:
        if r.target_sample is not None and r.ok:
            attempts[r.target_sample] += 1
        for s in r.carried:
            last_carrier[s] = r
    # what the last perception said about each piece still lying there
    abstained: set[str] = set()
    why_left: dict[str, str] = {}
    skipped = dict(last_decision.skipped) if last_decision is not None else {}
    if feed.scene is not None and last_objects:
        for o in last_objects:
            sid = _top_piece_at(feed.scene, o.centroid_mm)
            if sid is None:
                continue
            if o.object_id in skipped:
                why_left[sid] = skipped[o.object_id]
            if o.label is None:
                abstained.add(sid)
    out = []
    for sid in cell.sample_ids:
        where = cell.where(sid)
        f = fibre[sid]
        want = bins.get(f)
        n = attempts[sid]
        if where.startswith("bin:"):
            b = where[4:]
            if b == want:
                out.append(PieceOutcome(sid, f, where, True, None, "in its bin", n))
                continue
            carrier = last_carrier.get(sid)
            if carrier is not None and carrier.target_sample == sid and fibre_of(carrier.label) != f:
                out.append(PieceOutcome(sid, f, where, False, "misclassified", f"taken as {carrier.label}", n))
            elif carrier is not None and carrier.target_sample != sid:
                out.append(
                    PieceOutcome(sid, f, where, False, "double_pick", f"carried with {carrier.target_sample}", n)
                )
            else:
                out.append(PieceOutcome(sid, f, where, False, "dropped", "fell into a wrong bin", n))
        elif where == "table":
            st = cell.piece_state(sid)
            if any(math.hypot(st.xyz_mm[0] - x, st.xyz_mm[1] - y) < 40.0 for x, y in unreachable_spots):
                out.append(PieceOutcome(sid, f, where, False, "unreachable", "the arm could not reach it", n))
            elif sid in abstained:
                out.append(
                    PieceOutcome(
                        sid, f, where, False, "abstained", "perception gave no label: " + why_left.get(sid, "-"), n
                    )
                )
            else:
                why = f"still on the table after {n} pick(s)" if n else "never picked (not pickable as perceived)"
                if sid in why_left:
                    why += f"; last decision: {why_left[sid]}"
                out.append(PieceOutcome(sid, f, where, False, "missed", why, n))
        else:
            out.append(PieceOutcome(sid, f, where, False, "dropped", f"lost: {where}", n))
    return out
