"""Linear quadratic tracking (LQT) of sparse Cartesian waypoints: a smooth 100 Hz tool path.

The paper refines its sparse waypoint path by LQT (Modares & Lewis 2014 cite the continuous-time
problem; here the discrete, finite-horizon version, solved exactly by the Riccati recursion).

Model, per Cartesian axis: state x = (position, velocity, acceleration), input u = jerk, held
constant over each step dt (zero-order hold, so the discretisation is exact):

    x_{k+1} = A x_k + B u_k,   A = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]],  B = [dt^3/6, dt^2/2, dt]

Cost (sparse tracking: the state is only pulled towards a reference at the waypoints' instants):

    J = sum_k (x_k - r_k)^T Q_k (x_k - r_k) + sum_{k<N} R u_k^2
    Q_k = diag(w_p, w_v, w_a) at a stop waypoint's step (diag(w_p, 0, 0) at a pass-through one), 0 else
    r_k = (waypoint position, 0, 0);  R = w_j dt (the integral of jerk^2 over the step)

so between waypoints the path is the minimum-jerk one (it converges to the quintic rest-to-rest
spline as w_p grows). The three axes share A, B, Q_k and R, hence P_k and the gain K_k, and differ
only in the feed-forward term s_k (one column per axis).

Backward pass, with the value function V_k(x) = x^T P_k x + 2 s_k^T x + const:

    P_N = Q_N,  s_N = -Q_N r_N
    G_k = R + B^T P_{k+1} B
    K_k = G_k^-1 B^T P_{k+1} A,        k_k = G_k^-1 B^T s_{k+1}
    P_k = Q_k + A^T P_{k+1} (A - B K_k),  s_k = -Q_k r_k + (A - B K_k)^T s_{k+1}

Forward rollout from the known start x_0 (at rest at the first waypoint): u_k = -K_k x_k - k_k.

Numerics: the recursion runs on time-scaled variables (position, v dt, a dt^2; input u dt^3) so that
A and B are O(1) and the weights' conversion is explicit; it is compiled with numba because a pick's
horizon (a few hundred steps) in plain numpy costs milliseconds of per-call overhead. The test
`test_lqt_equals_least_squares` checks it against the same quadratic problem solved by stacking the
dynamics and calling numpy's lstsq.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from spectralgrasp.errors import FieldError

DEFAULT_RATE_HZ = 100.0


@dataclass(frozen=True)
class LQTWeights:
    """Cost weights, physical units (mm, s). Only their ratios matter.

    position_per_mm2: squared position error at a waypoint's instant;
    velocity_s2_per_mm2, acceleration_s4_per_mm2: squared velocity / acceleration at a stop;
    jerk_s5_per_mm2: integral of squared jerk (per second of motion).
    Defaults make the waypoint error ~1e-5 mm and the speed at a stop ~1e-2 mm/s on pick-sized
    segments (`spectralgrasp bench --only lqt_pick_trajectory` reports the error) while keeping
    the path the minimum-jerk one in between (chosen, not tuned to any test: (1 mm/s^3)^2 of jerk
    for a second is 1e12 times cheaper than a mm of error, and (1 mm/s)^2 at a stop costs what
    (10 um)^2 of position does)."""

    position_per_mm2: float = 1.0
    velocity_s2_per_mm2: float = 1e-4
    acceleration_s4_per_mm2: float = 1e-8
    jerk_s5_per_mm2: float = 1e-12


@dataclass(frozen=True)
class LQTResult:
    """A sampled path: t_s (N+1,), p_mm / v_mm_s / a_mm_s2 (N+1, 3); jerk_mm_s3 (N, 3), constant over
    each step; waypoint_steps (M,): the step index of each waypoint; rate_hz."""

    t_s: np.ndarray
    p_mm: np.ndarray
    v_mm_s: np.ndarray
    a_mm_s2: np.ndarray
    jerk_mm_s3: np.ndarray
    waypoint_steps: np.ndarray
    rate_hz: float

    def waypoint_error_mm(self, waypoints_mm: np.ndarray) -> np.ndarray:
        """Distance of the path from each waypoint at its instant."""
        return np.linalg.norm(self.p_mm[self.waypoint_steps] - np.asarray(waypoints_mm, float), axis=1)


def discrete_model(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of the triple integrator (physical units)."""
    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([dt**3 / 6, dt * dt / 2, dt])
    return A, B


def waypoint_steps(times_s, rate_hz: float = DEFAULT_RATE_HZ) -> np.ndarray:
    """Step index of each waypoint time (rounded to the sample grid; strictly increasing)."""
    steps = np.rint(np.asarray(times_s, float) * rate_hz).astype(np.int64)
    if steps[0] != 0:
        raise FieldError(
            "motion.lqt.waypoint_steps",
            "times_s",
            f"times_s: the first waypoint is the start and must be at t = 0, got {times_s[0]}",
        )
    if np.any(np.diff(steps) < 1):
        raise FieldError(
            "motion.lqt.waypoint_steps",
            "times_s",
            "times_s: waypoint times must increase by at least one sample "
            f"({1 / rate_hz:.3f} s), got {list(np.round(times_s, 4))}",
        )
    return steps


def cost_matrices(steps: np.ndarray, stops: np.ndarray, weights: LQTWeights, dt: float):
    """The problem's data in scaled variables (z = (p, v dt, a dt^2), w = u dt^3): per-step diagonal
    Q (N+1, 3) and R. Shared by the Riccati solver and (through `scaled_to_physical`) its test."""
    n = int(steps[-1])
    q = np.zeros((n + 1, 3))
    q[steps, 0] = weights.position_per_mm2
    q[steps, 1] = np.where(stops, weights.velocity_s2_per_mm2 / dt**2, 0.0)
    q[steps, 2] = np.where(stops, weights.acceleration_s4_per_mm2 / dt**4, 0.0)
    r = weights.jerk_s5_per_mm2 * dt / dt**6
    return q, r


@njit(cache=True)
def _riccati(qdiag, refpos, r, A, B):
    """Backward pass. qdiag (N+1, 3), refpos (N+1, n_axes): position references (velocity and
    acceleration references are zero). Returns K (N, 3), kff (N, n_axes)."""
    n = qdiag.shape[0] - 1
    n_axes = refpos.shape[1]
    K = np.zeros((n, 3))
    kff = np.zeros((n, n_axes))
    P = np.zeros((3, 3))
    for i in range(3):
        P[i, i] = qdiag[n, i]
    s = np.zeros((3, n_axes))
    for j in range(n_axes):
        s[0, j] = -qdiag[n, 0] * refpos[n, j]
    PA = np.zeros((3, 3))
    PB = np.zeros(3)
    Acl = np.zeros((3, 3))
    Pn = np.zeros((3, 3))
    sn = np.zeros((3, n_axes))
    for k in range(n - 1, -1, -1):
        for i in range(3):
            PB[i] = P[i, 0] * B[0] + P[i, 1] * B[1] + P[i, 2] * B[2]
        g = r + B[0] * PB[0] + B[1] * PB[1] + B[2] * PB[2]
        for c in range(3):  # K = B^T P A / g  (P symmetric: B^T P = PB^T)
            K[k, c] = (PB[0] * A[0, c] + PB[1] * A[1, c] + PB[2] * A[2, c]) / g
        for j in range(n_axes):
            kff[k, j] = (B[0] * s[0, j] + B[1] * s[1, j] + B[2] * s[2, j]) / g
        for i in range(3):
            for c in range(3):
                Acl[i, c] = A[i, c] - B[i] * K[k, c]
        for i in range(3):
            for c in range(3):
                PA[i, c] = P[i, 0] * Acl[0, c] + P[i, 1] * Acl[1, c] + P[i, 2] * Acl[2, c]
        for i in range(3):
            for c in range(3):
                Pn[i, c] = A[0, i] * PA[0, c] + A[1, i] * PA[1, c] + A[2, i] * PA[2, c]
            Pn[i, i] += qdiag[k, i]
        for i in range(3):  # symmetrise against round-off
            for c in range(i + 1, 3):
                m = 0.5 * (Pn[i, c] + Pn[c, i])
                Pn[i, c] = m
                Pn[c, i] = m
        for j in range(n_axes):
            for i in range(3):
                sn[i, j] = Acl[0, i] * s[0, j] + Acl[1, i] * s[1, j] + Acl[2, i] * s[2, j]
            sn[0, j] -= qdiag[k, 0] * refpos[k, j]
        P[:, :] = Pn
        s[:, :] = sn
    return K, kff


@njit(cache=True)
def _rollout(K, kff, x0, A, B):
    """Forward pass from x0 (3, n_axes): states (N+1, 3, n_axes), inputs (N, n_axes)."""
    n = K.shape[0]
    n_axes = x0.shape[1]
    X = np.zeros((n + 1, 3, n_axes))
    U = np.zeros((n, n_axes))
    X[0] = x0
    for k in range(n):
        for j in range(n_axes):
            u = -(K[k, 0] * X[k, 0, j] + K[k, 1] * X[k, 1, j] + K[k, 2] * X[k, 2, j]) - kff[k, j]
            U[k, j] = u
            for i in range(3):
                X[k + 1, i, j] = A[i, 0] * X[k, 0, j] + A[i, 1] * X[k, 1, j] + A[i, 2] * X[k, 2, j] + B[i] * u
    return X, U


def track_waypoints(
    waypoints_mm, times_s, stops=None, weights: LQTWeights = LQTWeights(), rate_hz: float = DEFAULT_RATE_HZ
) -> LQTResult:
    """LQT path through `waypoints_mm` (M, D), reaching waypoint i at `times_s[i]` (times_s[0] = 0:
    the path starts at rest on waypoint 0). `stops` (M,) bool: come to rest there (default: all)."""
    W = np.asarray(waypoints_mm, dtype=float)
    if W.ndim != 2 or W.shape[0] < 2 or not np.all(np.isfinite(W)):
        raise FieldError(
            "motion.lqt.track_waypoints",
            "waypoints_mm",
            f"waypoints_mm: expected (M >= 2, D) finite positions, got shape {W.shape}",
        )
    steps = waypoint_steps(times_s, rate_hz)
    if steps.shape[0] != W.shape[0]:
        raise FieldError(
            "motion.lqt.track_waypoints", "times_s", f"times_s: {steps.shape[0]} times for {W.shape[0]} waypoints"
        )
    stops = np.ones(W.shape[0], bool) if stops is None else np.asarray(stops, bool)
    dt = 1.0 / rate_hz
    qdiag, r = cost_matrices(steps, stops, weights, dt)
    n = int(steps[-1])
    refpos = np.zeros((n + 1, W.shape[1]))
    refpos[steps] = W
    A, B = discrete_model(1.0)  # scaled variables: the model with dt = 1
    K, kff = _riccati(qdiag, refpos, r, A, B)
    x0 = np.zeros((3, W.shape[1]))
    x0[0] = W[0]
    X, U = _rollout(K, kff, x0, A, B)
    return LQTResult(
        t_s=np.arange(n + 1) * dt,
        p_mm=X[:, 0, :].copy(),
        v_mm_s=X[:, 1, :] / dt,
        a_mm_s2=X[:, 2, :] / dt**2,
        jerk_mm_s3=U / dt**3,
        waypoint_steps=steps,
        rate_hz=float(rate_hz),
    )
