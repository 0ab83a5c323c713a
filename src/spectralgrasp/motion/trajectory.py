"""Waypoints -> smooth Cartesian path (LQT, 100 Hz) -> joint angles per sample -> JointTrajectory.

`plan_trajectory` does, in order:
  1. IK of every waypoint (tool down): an unreachable one raises `UnreachableError` naming it, before
     any time is spent on the path.
  2. Segment times from the limits (`timing.segment_times_s`); a dwell at a waypoint (cup on, cup
     off) is a zero-length segment held still.
  3. LQT through the waypoints, stopping at each (`lqt.track_waypoints`).
  4. Cartesian limit check per segment, IK of every sample (seeded by the previous one, so the arm
     keeps its posture), joint limit check per segment. A segment that breaks a limit is re-timed
     with ruckig under limits lowered by the violation ratio (`timing.ruckig_segment`), and steps
     3-4 repeat for it; after `max_retime_rounds` the planner gives up with a `MotionError`.
  5. Joint velocities by central differences of the 100 Hz joint samples.

The result has the shape of a ROS trajectory_msgs/JointTrajectory (joint_names, one point per
sample with positions, velocities, time_from_start) as plain arrays, plus the tool path and the
cup events. `to_dict` gives exactly the JSON of `spectralgrasp trajectory`:
rate_hz, time_from_start_s (N), xyz_mm (N x 3), joint_names, positions_rad (N x 6),
velocities_rad_s (N x 6).

`pick_waypoints` builds the pick of the sorting cell: start -> above the target -> descend to the
cup's hover gap (cup on, dwell) -> lift -> transit over the bin -> lower to the release point
(cup off, dwell) -> retreat up. A horizontal move that would pass over the base column goes round
it through via-points that the arm passes without stopping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from spectralgrasp.errors import FieldError, MotionError, UnreachableError
from spectralgrasp.motion.arm import DEFAULT_TOOL_LENGTH_MM, JOINT_NAMES
from spectralgrasp.motion.kinematics import DEFAULT_WORKSPACE, DownwardIK, Workspace, _solver
from spectralgrasp.motion.lqt import DEFAULT_RATE_HZ, LQTWeights, track_waypoints
from spectralgrasp.motion.timing import (
    CartesianLimits,
    JointLimits,
    LimitReport,
    check_cartesian,
    check_joints,
    ruckig_segment,
    segment_times_s,
)

# A sample-to-sample joint change this large is a posture flip, not motion (~1150 deg/s at 100 Hz).
_MAX_JOINT_STEP_RAD = 0.2

TRAJECTORY_FIELDS = ("rate_hz", "time_from_start_s", "xyz_mm", "joint_names", "positions_rad", "velocities_rad_s")


@dataclass(frozen=True)
class TrajectoryEvent:
    """Something the cell does at a time along the trajectory: 'cup_on' or 'cup_off'."""

    time_s: float
    name: str
    waypoint: int  # index into the plan's waypoints


@dataclass(frozen=True)
class JointTrajectory:
    """A planned motion, sampled at rate_hz (N samples). Joint order J1..J6."""

    joint_names: tuple[str, ...]
    time_from_start_s: np.ndarray  # (N,)
    positions_rad: np.ndarray  # (N, 6)
    velocities_rad_s: np.ndarray  # (N, 6)
    xyz_mm: np.ndarray  # (N, 3) tool centre, robot base frame
    rate_hz: float
    events: tuple[TrajectoryEvent, ...] = ()
    waypoint_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # arrival at each waypoint
    retimed_segments: tuple[tuple[int, int], ...] = ()  # (from, to) waypoint pairs slowed down for a limit
    cartesian_report: LimitReport | None = None  # the whole path against the planner's cartesian_limits
    joint_report: LimitReport | None = None

    @property
    def duration_s(self) -> float:
        return float(self.time_from_start_s[-1])

    def to_dict(self) -> dict:
        """Exactly the fields of the `spectralgrasp trajectory` JSON."""
        return {
            "rate_hz": float(self.rate_hz),
            "time_from_start_s": np.round(self.time_from_start_s, 6).tolist(),
            "xyz_mm": np.round(self.xyz_mm, 4).tolist(),
            "joint_names": list(self.joint_names),
            "positions_rad": np.round(self.positions_rad, 8).tolist(),
            "velocities_rad_s": np.round(self.velocities_rad_s, 8).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict, source: str = "trajectory") -> "JointTrajectory":
        """Read the JSON form back (checks the fields and their shapes)."""
        missing = [k for k in TRAJECTORY_FIELDS if k not in d]
        if missing:
            raise FieldError(source, missing[0], "missing", f"a trajectory has {', '.join(TRAJECTORY_FIELDS)}")
        names = tuple(str(n) for n in d["joint_names"])
        t = np.asarray(d["time_from_start_s"], float)
        arrays = {}
        for key, width in (("xyz_mm", 3), ("positions_rad", len(names)), ("velocities_rad_s", len(names))):
            a = np.asarray(d[key], float)
            if a.shape != (t.shape[0], width):
                raise FieldError(source, key, f"shape {a.shape}, expected ({t.shape[0]}, {width})")
            arrays[key] = a
        if t.ndim != 1 or np.any(np.diff(t) <= 0):
            raise FieldError(source, "time_from_start_s", "must be a strictly increasing list of seconds")
        return cls(names, t, arrays["positions_rad"], arrays["velocities_rad_s"], arrays["xyz_mm"], float(d["rate_hz"]))


@dataclass(frozen=True)
class PickMotion:
    """Heights and waits of a pick (mm, s; ASSUMED values for a ~50 mm textile and a Bernoulli cup).

    hover_gap_mm: the cup face above the piece's top when the cup switches on (non-contact gripper,
    it levitates the piece across a small gap); approach/lift/retreat: vertical travel above the pick
    and release points, so the cup comes down and leaves straight; grip_dwell_s: time for the air
    flow to lift the piece before moving; release_dwell_s: time for it to fall off."""

    approach_height_mm: float = 80.0
    hover_gap_mm: float = 3.0
    lift_height_mm: float = 80.0
    retreat_height_mm: float = 60.0
    transit_z_mm: float | None = None  # absolute transit height; default: the higher of lift/retreat
    grip_dwell_s: float = 0.3
    release_dwell_s: float = 0.3
    # Horizontal moves keep the tool this far from the J1 axis: a straight line from one side of the
    # base to the other would take the wrist over the base column, so such a move goes round it
    # through pass-through via-points on an arc (the arm turns on J1 instead).
    base_clearance_mm: float = 140.0


@dataclass(frozen=True)
class PickPlan:
    """Waypoints of one pick (M, 3; robot base frame, mm), what each is, the hold at each (s), the
    cup events fired on arrival at a waypoint (index, 'cup_on' | 'cup_off'), and which waypoints the
    arm stops at (via-points round the base are passed through)."""

    waypoints_mm: np.ndarray
    labels: tuple[str, ...]
    dwell_s: np.ndarray
    events: tuple[tuple[int, str], ...]
    stops: np.ndarray | None = None


def _clearance_xy(a, b) -> float:
    """Closest approach of the segment a -> b (xy) to the J1 axis (the origin)."""
    a, b = np.asarray(a[:2], float), np.asarray(b[:2], float)
    d = b - a
    t = 0.0 if not d.any() else float(np.clip(-(a @ d) / (d @ d), 0.0, 1.0))
    return float(np.linalg.norm(a + t * d))


def around_base(a_mm, b_mm, clearance_mm: float) -> list[np.ndarray]:
    """Via-points (possibly none) that take a move from a to b round the J1 axis at least
    `clearance_mm` from it: on an arc at the mean radius, turning the way that does not pass behind
    the base (azimuth +-180 deg, where J1 cannot go), z interpolated."""
    a, b = np.asarray(a_mm, float), np.asarray(b_mm, float)
    # An end inside the circle cannot be helped: keep just inside the nearer end instead.
    clearance_mm = min(clearance_mm, 0.95 * math.hypot(a[0], a[1]), 0.95 * math.hypot(b[0], b[1]))
    if _clearance_xy(a, b) >= clearance_mm:
        return []
    phi_a, phi_b = math.atan2(a[1], a[0]), math.atan2(b[1], b[0])
    sweep = phi_b - phi_a  # in (-2 pi, 2 pi), never crossing +-pi
    r = max(0.5 * (math.hypot(a[0], a[1]) + math.hypot(b[0], b[1])), clearance_mm * 1.15)
    for k in range(2, 13):
        vias = []
        for i in range(1, k):
            f = i / k
            phi = phi_a + sweep * f
            vias.append(np.array([r * math.cos(phi), r * math.sin(phi), a[2] + (b[2] - a[2]) * f]))
        path = [a, *vias, b]
        if all(_clearance_xy(p, q) >= clearance_mm for p, q in zip(path[:-1], path[1:])):
            return vias
    return vias


def pick_waypoints(start_mm, pick_mm, release_mm, motion: PickMotion = PickMotion()) -> PickPlan:
    """The pick: start -> above -> descend (cup on) -> lift -> transit over the bin -> release point
    (cup off) -> retreat. `pick_mm` is the top of the piece at the suction point, `release_mm` where
    the cup lets go over its bin (both base frame, mm)."""
    s, p, r = (np.asarray(v, float).reshape(3) for v in (start_mm, pick_mm, release_mm))
    up = np.array([0.0, 0.0, 1.0])
    above = p + up * motion.approach_height_mm
    grip = p + up * motion.hover_gap_mm
    lift = p + up * motion.lift_height_mm
    retreat = r + up * motion.retreat_height_mm
    z_transit = motion.transit_z_mm if motion.transit_z_mm is not None else max(lift[2], retreat[2])
    lift[2] = max(lift[2], z_transit)
    transit = np.array([r[0], r[1], z_transit])
    retreat[2] = max(retreat[2], z_transit)
    route = [("start", s, True)]
    route += [
        (f"via {i + 1} to above", v, False) for i, v in enumerate(around_base(s, above, motion.base_clearance_mm))
    ]
    route += [("above", above, True), ("grip", grip, True), ("lift", lift, True)]
    route += [
        (f"via {i + 1} to transit", v, False)
        for i, v in enumerate(around_base(lift, transit, motion.base_clearance_mm))
    ]
    route += [("transit", transit, True), ("release", r, True), ("retreat", retreat, True)]
    labels = tuple(name for name, _, _ in route)
    W = np.array([p for _, p, _ in route])
    stops = np.array([st for _, _, st in route])
    dwell = np.zeros(len(W))
    i_grip, i_release = labels.index("grip"), labels.index("release")
    dwell[i_grip], dwell[i_release] = motion.grip_dwell_s, motion.release_dwell_s
    return PickPlan(W, labels, dwell, ((i_grip, "cup_on"), (i_release, "cup_off")), stops)


@dataclass
class _Segment:
    start: int  # waypoint indices (equal for a hold)
    end: int
    duration_s: float
    ruckig: CartesianLimits | None = None  # re-timed with ruckig under these limits


def _schedule(W, dwell, stops, limits: CartesianLimits, rate_hz: float, segment_limits=None) -> list[_Segment]:
    move_t = segment_times_s(W, limits, rate_hz, stops=stops, segment_limits=segment_limits)
    segments: list[_Segment] = []
    for i in range(W.shape[0]):
        if dwell[i] > 0:
            segments.append(_Segment(i, i, float(np.ceil(dwell[i] * rate_hz - 1e-9) / rate_hz)))
        if i < W.shape[0] - 1:
            segments.append(_Segment(i, i + 1, float(move_t[i])))
    return segments


def _stops(M: int, stops, dwell) -> np.ndarray:
    st = np.ones(M, bool) if stops is None else np.asarray(stops, bool).copy()
    if st.shape != (M,):
        raise MotionError(f"stops: expected {M} booleans, got shape {st.shape}")
    st[0] = st[-1] = True
    st[np.asarray(dwell) > 0] = True  # a hold is a stop
    return st


def _lqt_points(W, segments, stops):
    pts = np.array([W[segments[0].start]] + [W[s.end] for s in segments])
    st = np.array([True] + [bool(stops[s.end]) or s.start == s.end for s in segments])
    times = np.concatenate([[0.0], np.cumsum([s.duration_s for s in segments])])
    return pts, times, st


def lqt_schedule(
    waypoints_mm,
    dwell_s=None,
    limits: CartesianLimits = CartesianLimits(),
    rate_hz: float = DEFAULT_RATE_HZ,
    stops=None,
    segment_limits=None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The LQT's input for these waypoints, as `plan_trajectory` builds it: the points (a dwell
    repeats its waypoint), their times (s, from the segment-time rule) and which are stops."""
    W = np.asarray(waypoints_mm, float)
    dwell = np.zeros(W.shape[0]) if dwell_s is None else np.asarray(dwell_s, float)
    st = _stops(W.shape[0], stops, dwell)
    return _lqt_points(W, _schedule(W, dwell, st, limits, rate_hz, segment_limits), st)


def _sample_segments(W, segments, stops, weights, rate_hz):
    """LQT over every segment, ruckig pieces spliced in. Returns p, v, a, jerk (stacked samples) and
    the first sample index of every segment."""
    pts, times, st = _lqt_points(W, segments, stops)
    lqt = track_waypoints(pts, times, stops=st, weights=weights, rate_hz=rate_hz)
    ps, vs, as_, js, starts = [], [], [], [], []
    n = 0
    for i, seg in enumerate(segments):
        k0, k1 = lqt.waypoint_steps[i], lqt.waypoint_steps[i + 1]
        if seg.ruckig is not None and seg.start != seg.end:
            p, v, a, j, _ = ruckig_segment(W[seg.start], W[seg.end], seg.ruckig, rate_hz)
            p, v, a = p[:-1], v[:-1], a[:-1]
        else:
            p, v, a, j = lqt.p_mm[k0:k1], lqt.v_mm_s[k0:k1], lqt.a_mm_s2[k0:k1], lqt.jerk_mm_s3[k0:k1]
        starts.append(n)
        n += p.shape[0]
        ps.append(p), vs.append(v), as_.append(a), js.append(j)
    ps.append(lqt.p_mm[-1:]), vs.append(lqt.v_mm_s[-1:]), as_.append(lqt.a_mm_s2[-1:])
    starts.append(n)
    return np.vstack(ps), np.vstack(vs), np.vstack(as_), np.vstack(js), np.array(starts)


def plan_trajectory(
    waypoints_mm,
    *,
    yaw_rad: float = 0.0,
    q_start=None,
    dwell_s=None,
    events=(),
    stops=None,
    cartesian_limits: CartesianLimits = CartesianLimits(),
    segment_limits=None,
    joint_limits: JointLimits = JointLimits(),
    rate_hz: float = DEFAULT_RATE_HZ,
    tool_length_mm: float = DEFAULT_TOOL_LENGTH_MM,
    workspace: Workspace = DEFAULT_WORKSPACE,
    weights: LQTWeights = LQTWeights(),
    labels=None,
    max_retime_rounds: int = 4,
    ik: DownwardIK | None = None,
) -> JointTrajectory:
    """Plan a tool-down motion through `waypoints_mm` (M >= 2, robot base frame; the first is where
    the tool is now), stopping at each (or passing through where `stops[i]` is False; the first,
    the last and any with a dwell are stops), holding `dwell_s[i]` at waypoint i, firing `events`
    ((waypoint index, name), ...) on arrival. `segment_limits` (M-1,): CartesianLimits for the move
    from waypoint i to i+1 (e.g. a slow final descent), None for `cartesian_limits`. Raises
    `UnreachableError` naming the first unreachable waypoint (label or index), `MotionError` if a
    limit cannot be met."""
    W = np.asarray(waypoints_mm, dtype=float)
    if W.ndim != 2 or W.shape[1] != 3 or W.shape[0] < 2:
        raise MotionError(f"waypoints_mm: expected at least two [x, y, z] points, got shape {W.shape}")
    if not np.all(np.isfinite(W)):
        raise MotionError("waypoints_mm: every coordinate must be a finite number of mm")
    M = W.shape[0]
    dwell = np.zeros(M) if dwell_s is None else np.asarray(dwell_s, float)
    names = tuple(labels) if labels is not None else tuple(f"waypoint {i}" for i in range(M))
    ik = ik or _solver(float(tool_length_mm), workspace)
    dt = 1.0 / rate_hz

    for i, name in events:
        if not 0 <= int(i) < M:
            raise MotionError(f"events: event {name!r} at waypoint {i}, but there are {M} waypoints")

    # 1. Every waypoint reachable, each IK seeded by the previous answer (the first by q_start, or
    # the ready pose facing it).
    q = None if q_start is None else np.asarray(q_start, float)
    q_way = []
    for i, w in enumerate(W):
        res = ik.solve(w, yaw_rad, q)
        if not res.ok:
            raise UnreachableError(names[i], w, res.reason, i)
        q = res.q
        q_way.append(q)

    # 2. Segments: moves between waypoints, holds at waypoints with a dwell.
    stop = _stops(M, stops, dwell)
    if segment_limits is not None and len(segment_limits) != M - 1:
        raise MotionError(f"segment_limits: expected {M - 1} entries (one per move), got {len(segment_limits)}")
    seg_lim = (
        [cartesian_limits] * (M - 1) if segment_limits is None else [x or cartesian_limits for x in segment_limits]
    )
    segments = _schedule(W, dwell, stop, cartesian_limits, rate_hz, seg_lim)

    retimed: set[int] = set()
    for _round in range(max_retime_rounds + 1):
        p, v, a, jerk, starts = _sample_segments(W, segments, stop, weights, rate_hz)
        # 4. IK per sample, warm-started.
        Q = np.empty((p.shape[0], 6))
        qk = q_way[0]
        for k in range(p.shape[0]):
            if k and np.max(np.abs(p[k] - p[k - 1])) < 1e-3:  # holding still (dwell): same joints
                Q[k] = qk
                continue
            res = ik.solve(p[k], yaw_rad, qk, tol_mm=0.02)
            if not res.ok:
                seg = int(np.searchsorted(starts, k, side="right") - 1)
                s = segments[min(seg, len(segments) - 1)]
                raise UnreachableError(
                    f"the path from {names[s.start]} to {names[s.end]} at t = {k * dt:.2f} s", p[k], res.reason
                )
            jump = float(np.max(np.abs(res.q - qk)))
            if jump > _MAX_JOINT_STEP_RAD:
                raise MotionError(
                    f"at t = {k * dt:.2f} s, tool at {np.round(p[k], 1).tolist()} mm, the arm would "
                    f"change posture (a joint jumps {np.degrees(jump):.0f} deg in one sample): the "
                    "path passes a singularity or a joint limit (fix: move the waypoints)"
                )
            qk = res.q
            Q[k] = qk
        bad = []
        for i, s in enumerate(segments):
            if s.start == s.end:
                continue
            k0, k1 = starts[i], starts[i + 1] + 1
            cart = check_cartesian(v[k0:k1], a[k0:k1], jerk[k0 : k1 - 1], seg_lim[s.start], dt)
            # Pad with the neighbours so the finite differences at the joins are the real ones.
            j0, j1 = max(0, k0 - 2), min(Q.shape[0], k1 + 2)
            joint = check_joints(Q[j0:j1], dt, joint_limits)
            if not (cart.ok and joint.ok):
                bad.append((i, cart, joint))
        if not bad:
            break
        if _round == max_retime_rounds:
            i, cart, joint = bad[0]
            raise MotionError(
                f"segment {names[segments[i].start]} -> {names[segments[i].end]}: "
                f"{cart.describe('tool') if not cart.ok else joint.describe('joint')} after "
                f"{max_retime_rounds} rounds of time scaling"
            )
        stretched: set[int] = set()
        for i, cart, joint in bad:
            s = segments[i]
            if not (stop[s.start] and stop[s.end]):
                # Part of a run through pass-through waypoints: slow the whole run down uniformly
                # (a ruckig piece, at rest at both ends, would break the velocity at the via-points).
                lo, hi = s.start, s.end
                while not stop[lo]:
                    lo -= 1
                while not stop[hi]:
                    hi += 1
                run = [j for j, o in enumerate(segments) if lo <= o.start and o.end <= hi and o.start != o.end]
                if stretched.intersection(run):
                    continue
                c = max(cart.stretch(), joint.stretch()) * 1.05
                # Scale the run's cumulative times (not each leg's), so the time law keeps its shape.
                cum = np.ceil(np.cumsum([segments[j].duration_s for j in run]) * c * rate_hz - 1e-9)
                for m in range(1, cum.size):
                    cum[m] = max(cum[m], cum[m - 1] + 1)
                for j, n_steps in zip(run, np.diff(np.concatenate([[0.0], cum]))):
                    segments[j].duration_s = float(n_steps / rate_hz)
                stretched.update(run)
                retimed.update(run)
                continue
            k0, k1 = starts[i], starts[i + 1] + 1
            # Limits the segment reached, lowered by the worse of the two violation ratios.
            peak = check_cartesian(v[k0:k1], a[k0:k1], jerk[k0 : k1 - 1], CartesianLimits(1.0, 1.0, 1.0), dt).peak
            lim = seg_lim[s.start]
            base = s.ruckig or CartesianLimits(
                min(peak["velocity"], lim.velocity_mm_s),
                min(peak["acceleration"], lim.acceleration_mm_s2),
                min(peak["jerk"], lim.jerk_mm_s3),
            )
            rv = max(cart.ratio["velocity"], joint.ratio["velocity"], 1.0) * 1.05
            ra = max(cart.ratio["acceleration"], joint.ratio["acceleration"], 1.0) * 1.05
            rj = max(cart.ratio["jerk"], joint.ratio.get("jerk", 0.0), 1.0) * 1.05
            s.ruckig = base.scaled(1.0 / rv, 1.0 / ra, 1.0 / rj)
            s.duration_s = ruckig_segment(W[s.start], W[s.end], s.ruckig, rate_hz)[4]
            retimed.add(i)

    t = np.arange(p.shape[0]) * dt
    vel = np.gradient(Q, dt, axis=0)
    vel[0] = vel[-1] = 0.0  # starts and ends at rest (the LQT's residual ~1e-2 mm/s is noise)
    # Arrival at waypoint i: the end of the move into it.
    arrive = np.zeros(M)
    for i, s in enumerate(segments):
        if s.start != s.end:
            arrive[s.end] = starts[i + 1] * dt
    ev = tuple(TrajectoryEvent(float(arrive[i]), str(name), int(i)) for i, name in events)
    return JointTrajectory(
        joint_names=JOINT_NAMES,
        time_from_start_s=t,
        positions_rad=Q,
        velocities_rad_s=vel,
        xyz_mm=p,
        rate_hz=float(rate_hz),
        events=tuple(sorted(ev, key=lambda e: e.time_s)),
        waypoint_times_s=arrive,
        retimed_segments=tuple((segments[i].start, segments[i].end) for i in sorted(retimed)),
        cartesian_report=check_cartesian(v, a, jerk, cartesian_limits, dt),
        joint_report=check_joints(Q, dt, joint_limits),
    )


def plan_pick(
    start_mm, pick_mm, release_mm, *, motion: PickMotion = PickMotion(), yaw_rad: float = 0.0, q_start=None, **kwargs
) -> JointTrajectory:
    """`pick_waypoints` + `plan_trajectory`: the whole pick as one trajectory with its cup events."""
    plan = pick_waypoints(start_mm, pick_mm, release_mm, motion)
    return plan_trajectory(
        plan.waypoints_mm,
        yaw_rad=yaw_rad,
        q_start=q_start,
        dwell_s=plan.dwell_s,
        events=plan.events,
        stops=plan.stops,
        labels=plan.labels,
        **kwargs,
    )
