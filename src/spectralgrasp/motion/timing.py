"""Limits: checks of sampled motion, the segment-time rule, and time scaling with ruckig.

Three pieces:

1. `check_cartesian` / `check_joints`: peak speed, acceleration and jerk of a sampled motion against
   limits (Cartesian: norms of the tool's 3-D derivatives; joints: per joint), with the worst ratio
   and when it happens. Joint derivatives are finite differences of the 100 Hz samples.

2. `segment_times_s`: how long each waypoint-to-waypoint segment gets. The LQT with stops at the
   waypoints makes each segment (close to) the minimum-jerk quintic rest-to-rest motion over the
   distance d in time T, whose peaks are known in closed form:
       speed 1.875 d/T,  acceleration 5.7735 d/T^2,  jerk 60 d/T^3
   so the shortest T that keeps all three under the limits is the largest of
       1.875 d / v_max,  sqrt(5.7735 d / a_max),  cbrt(60 d / j_max)
   (rounded up to the sample grid, at least `min_segment_s`). Through pass-through waypoints the
   same rule times the whole run between two stops by its arc length.

3. `ruckig_segment`: time scaling where a limit is still violated (typically the
   joints near a wrist singularity, where a modest tool speed needs a fast J4/J6): the violating
   segment is replaced by ruckig's time-optimal jerk-limited rest-to-rest motion along the same
   straight line (one degree of freedom: the arc length), under limits lowered by the measured
   violation ratio. Ruckig's profile starts and ends at rest with zero acceleration, so it joins
   the neighbouring segments without a jump in position, velocity or acceleration
   (trajectory.py splices it in).

The Cartesian defaults are planning choices for a textile pick (not datasheet values): 1 m/s,
5 m/s^2 (about half a g) and 100 m/s^3; the joint limits are the arm's (arm.py; speeds unverified,
accelerations assumed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.motion.arm import JOINT_ACCEL_LIMITS_RAD_S2, JOINT_SPEED_LIMITS_RAD_S

# Peaks of the minimum-jerk (quintic) rest-to-rest profile over unit distance and unit time.
MIN_JERK_PEAK_SPEED = 1.875
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)  # 5.7735
MIN_JERK_PEAK_JERK = 60.0


@dataclass(frozen=True)
class CartesianLimits:
    """Tool-centre limits (norms of the 3-D velocity, acceleration, jerk)."""

    velocity_mm_s: float = 1000.0
    acceleration_mm_s2: float = 5000.0
    jerk_mm_s3: float = 100000.0

    def __post_init__(self) -> None:
        for name in ("velocity_mm_s", "acceleration_mm_s2", "jerk_mm_s3"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FieldError(
                    "CartesianLimits", name, f"must be a finite number > 0, got {v}", "give the limit in its unit"
                )

    def scaled(self, v: float, a: float, j: float) -> "CartesianLimits":
        return CartesianLimits(self.velocity_mm_s * v, self.acceleration_mm_s2 * a, self.jerk_mm_s3 * j)


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits (J1..J6); jerk is not checked when None (no published figure)."""

    velocity_rad_s: tuple[float, ...] = tuple(JOINT_SPEED_LIMITS_RAD_S)
    acceleration_rad_s2: tuple[float, ...] = tuple(JOINT_ACCEL_LIMITS_RAD_S2)
    jerk_rad_s3: tuple[float, ...] | None = None


@dataclass(frozen=True)
class LimitReport:
    """Peaks and their ratio to the limit (> 1: violated) for velocity, acceleration, jerk; `worst`
    names the quantity with the largest ratio, `worst_time_s` when, `worst_index` which joint (or -1
    for the Cartesian norm)."""

    peak: dict[str, float]
    ratio: dict[str, float]
    worst: str
    worst_time_s: float
    worst_index: int = -1
    ok: bool = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "ok", all(r <= 1.0 + 1e-9 for r in self.ratio.values()))

    def describe(self, what: str = "") -> str:
        if self.ok:
            return f"{what} within limits".strip()
        joint = f" of J{self.worst_index + 1}" if self.worst_index >= 0 else ""
        return (
            f"{what} {self.worst}{joint} is {self.ratio[self.worst]:.2f} x its limit at t = {self.worst_time_s:.2f} s"
        ).strip()

    def stretch(self) -> float:
        """The time-scaling factor that brings every quantity to its limit if the path is kept and
        only slowed uniformly (speed scales as 1/c, acceleration 1/c^2, jerk 1/c^3)."""
        r = self.ratio
        return max(1.0, r.get("velocity", 0.0), math.sqrt(r.get("acceleration", 0.0)), math.cbrt(r.get("jerk", 0.0)))


def _report(series: dict[str, np.ndarray], limits: dict[str, np.ndarray | float | None], dt: float) -> LimitReport:
    peak, ratio, where = {}, {}, {}
    for name, x in series.items():
        lim = limits.get(name)
        if lim is None or x.size == 0:
            continue
        rel = np.abs(x) / np.asarray(lim, float)
        flat = int(np.argmax(rel))
        idx = np.unravel_index(flat, rel.shape)
        peak[name] = float(np.abs(x)[idx])
        ratio[name] = float(rel[idx])
        where[name] = (idx[0] * dt, int(idx[1]) if rel.ndim > 1 else -1)
    worst = max(ratio, key=ratio.get)
    return LimitReport(peak, ratio, worst, float(where[worst][0]), where[worst][1])


def check_cartesian(
    v_mm_s: np.ndarray, a_mm_s2: np.ndarray, jerk_mm_s3: np.ndarray, limits: CartesianLimits, dt: float
) -> LimitReport:
    """Norms of sampled tool velocity, acceleration (N, 3) and jerk (N-1, 3) against `limits`."""
    return _report(
        {
            "velocity": np.linalg.norm(v_mm_s, axis=1),
            "acceleration": np.linalg.norm(a_mm_s2, axis=1),
            "jerk": np.linalg.norm(jerk_mm_s3, axis=1),
        },
        {"velocity": limits.velocity_mm_s, "acceleration": limits.acceleration_mm_s2, "jerk": limits.jerk_mm_s3},
        dt,
    )


def joint_derivatives(q_rad: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity (central differences, N x 6), acceleration (N x 6) and jerk (N-1 x 6) of samples."""
    v = np.gradient(q_rad, dt, axis=0)
    a = np.gradient(v, dt, axis=0)
    j = np.diff(a, axis=0) / dt
    return v, a, j


def check_joints(q_rad: np.ndarray, dt: float, limits: JointLimits = JointLimits()) -> LimitReport:
    """Per-joint speed, acceleration (and jerk if limited) of sampled joint angles (N, 6)."""
    v, a, j = joint_derivatives(np.asarray(q_rad, float), dt)
    return _report(
        {"velocity": v, "acceleration": a, "jerk": j},
        {
            "velocity": np.asarray(limits.velocity_rad_s),
            "acceleration": np.asarray(limits.acceleration_rad_s2),
            "jerk": None if limits.jerk_rad_s3 is None else np.asarray(limits.jerk_rad_s3),
        },
        dt,
    )


def segment_time_s(distance_mm: float, limits: CartesianLimits, min_segment_s: float = 0.1) -> float:
    """Shortest minimum-jerk rest-to-rest time over `distance_mm` within the limits (see module doc)."""
    d = abs(float(distance_mm))
    return max(
        min_segment_s,
        MIN_JERK_PEAK_SPEED * d / limits.velocity_mm_s,
        math.sqrt(MIN_JERK_PEAK_ACCEL * d / limits.acceleration_mm_s2),
        math.cbrt(MIN_JERK_PEAK_JERK * d / limits.jerk_mm_s3),
    )


def _tightest(limits: list[CartesianLimits]) -> CartesianLimits:
    return CartesianLimits(
        min(x.velocity_mm_s for x in limits),
        min(x.acceleration_mm_s2 for x in limits),
        min(x.jerk_mm_s3 for x in limits),
    )


def segment_times_s(
    waypoints_mm,
    limits: CartesianLimits = CartesianLimits(),
    rate_hz: float = 100.0,
    min_segment_s: float = 0.1,
    stops=None,
    segment_limits=None,
) -> np.ndarray:
    """Duration of each segment between consecutive waypoints (M-1,), on the sample grid.

    `stops` (M,) bool, default all: the motion comes to rest there. A run of segments between two
    stops through pass-through waypoints is timed as one minimum-jerk motion along its arc length L
    (time `segment_time_s(L)`), each pass-through waypoint reached when the quintic profile has
    covered its share of L; so passing through a via-point costs no stop. `segment_limits` (M-1,)
    of CartesianLimits or None: a segment's own limits (a slow descent), `limits` where None; a run
    takes the tightest of its segments'."""
    W = np.asarray(waypoints_mm, float)
    d = np.linalg.norm(np.diff(W, axis=0), axis=1)
    seg_lim = [limits] * d.shape[0] if segment_limits is None else [x or limits for x in segment_limits]
    if len(seg_lim) != d.shape[0]:
        raise FieldError(
            "motion.timing.segment_times_s",
            "segment_limits",
            f"segment_limits: expected {d.shape[0]} entries (one per segment), got {len(seg_lim)}",
        )
    stop = np.ones(W.shape[0], bool) if stops is None else np.asarray(stops, bool).copy()
    stop[0] = stop[-1] = True
    grid = 1.0 / rate_hz
    out = np.zeros(d.shape[0])
    run = [0]
    for i in range(1, W.shape[0]):
        run.append(i)
        if not stop[i]:
            continue
        legs = d[run[0] : run[-1]]
        L = float(legs.sum())
        T = segment_time_s(L, _tightest(seg_lim[run[0] : run[-1]]), min_segment_s)
        if len(legs) == 1:
            out[run[0]] = math.ceil(T * rate_hz - 1e-9) * grid
        else:
            # Invert the quintic distance profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (monotone).
            tau = np.linspace(0.0, 1.0, 2001)
            frac = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
            share = np.cumsum(legs) / L if L > 0 else np.linspace(0, 1, len(legs) + 1)[1:]
            t_cum = np.ceil(np.interp(share, frac, tau) * T * rate_hz - 1e-9)
            t_cum[0] = max(t_cum[0], 1.0)
            for k in range(1, len(t_cum)):  # at least one sample per leg
                t_cum[k] = max(t_cum[k], t_cum[k - 1] + 1)
            out[run[0] : run[-1]] = np.diff(np.concatenate([[0.0], t_cum])) * grid
        run = [i]
    return out


def ruckig_segment(start_mm, end_mm, limits: CartesianLimits, rate_hz: float = 100.0):
    """Time-optimal jerk-limited rest-to-rest straight line from start to end (ruckig on the arc
    length), sampled at `rate_hz` and ending exactly at the end (duration rounded up to the grid).
    Returns p (n+1, 3), v (n+1, 3), a (n+1, 3), jerk (n, 3), duration_s."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    p0, p1 = np.asarray(start_mm, float), np.asarray(end_mm, float)
    d = float(np.linalg.norm(p1 - p0))
    if d < 1e-9:
        return p0[None, :].copy(), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((0, 3)), 0.0
    otg, inp, traj = Ruckig(1), InputParameter(1), Trajectory(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [d], [0.0], [0.0]
    inp.max_velocity = [limits.velocity_mm_s]
    inp.max_acceleration = [limits.acceleration_mm_s2]
    inp.max_jerk = [limits.jerk_mm_s3]
    # A duration on the sample grid: ask ruckig for at least that long (it slows the profile).
    if otg.calculate(inp, traj) not in (Result.Working, Result.Finished):
        raise FieldError(
            "motion.timing.ruckig_segment", "limits", f"ruckig could not time a {d:.1f} mm segment under {limits}"
        )
    n = int(math.ceil(traj.duration * rate_hz - 1e-9))
    inp.minimum_duration = n / rate_hz
    if otg.calculate(inp, traj) not in (Result.Working, Result.Finished):
        raise FieldError(
            "motion.timing.ruckig_segment",
            "rate_hz",
            f"ruckig could not time a {d:.1f} mm segment in {n / rate_hz:.2f} s",
        )
    s = np.zeros((n + 1, 3))
    for k in range(n + 1):
        pos, vel, acc = traj.at_time(min(k / rate_hz, traj.duration))
        s[k] = (pos[0], vel[0], acc[0])
    s[-1] = (d, 0.0, 0.0)
    u = (p1 - p0) / d
    p = p0 + s[:, :1] * u
    v = s[:, 1:2] * u
    a = s[:, 2:3] * u
    jerk = np.diff(a, axis=0) * rate_hz
    return p, v, a, jerk, n / rate_hz
