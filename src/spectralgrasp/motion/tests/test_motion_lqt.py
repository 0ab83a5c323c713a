"""LQT: passes the waypoints, is smooth and within limits, and equals the brute-force solution of
the same quadratic problem."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spectralgrasp.motion.lqt import LQTWeights, discrete_model, track_waypoints
from spectralgrasp.motion.timing import CartesianLimits, check_cartesian, segment_times_s

PICK = np.array(
    [[300, 0, 150], [350, 60, 90], [350, 60, 13], [350, 60, 90], [220, -250, 150], [220, -250, 100], [220, -250, 160]],
    float,
)


def _times(W, limits):
    return np.concatenate([[0.0], np.cumsum(segment_times_s(W, limits))])


def test_lqt_passes_the_waypoints_and_stops_there():
    limits = CartesianLimits()
    res = track_waypoints(PICK, _times(PICK, limits))
    assert res.waypoint_error_mm(PICK).max() < 0.01
    speed = np.linalg.norm(res.v_mm_s, axis=1)
    assert speed[res.waypoint_steps].max() < 1.0  # mm/s: at rest on every waypoint
    assert speed.max() > 300.0  # and it does move in between


def test_lqt_is_smooth_and_within_the_limits_the_times_were_made_for():
    limits = CartesianLimits(velocity_mm_s=800.0, acceleration_mm_s2=4000.0, jerk_mm_s3=60000.0)
    res = track_waypoints(PICK, _times(PICK, limits))
    rep = check_cartesian(res.v_mm_s, res.a_mm_s2, res.jerk_mm_s3, limits, 1 / res.rate_hz)
    assert rep.ok, rep.describe("tool")
    # Smooth: acceleration changes by at most jerk * dt per step, and the jerk itself is bounded.
    da = np.abs(np.diff(res.a_mm_s2, axis=0))
    assert da.max() <= limits.jerk_mm_s3 / res.rate_hz * (1 + 1e-9)
    assert np.abs(res.jerk_mm_s3).max() <= limits.jerk_mm_s3


def test_one_segment_is_the_minimum_jerk_quintic():
    # Rest to rest over one segment, the LQT optimum is the minimum-jerk polynomial 10s^3-15s^4+6s^5.
    W = np.array([[0.0, 0.0, 0.0], [100.0, -40.0, 20.0]])
    res = track_waypoints(W, [0.0, 0.6])
    s = res.t_s / 0.6
    quintic = W[0] + (W[1] - W[0]) * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]
    assert np.abs(res.p_mm - quintic).max() < 0.05


def _brute_force(W, steps, stops, weights, dt):
    """Stack the dynamics X = Phi x0 + Gamma U and solve the same cost with lstsq, per axis."""
    A, B = discrete_model(dt)
    n = int(steps[-1])
    Phi = np.zeros((n + 1, 3, 3))
    Gam = np.zeros((n + 1, 3, n))
    Phi[0] = np.eye(3)
    for k in range(n):
        Phi[k + 1] = A @ Phi[k]
        Gam[k + 1] = A @ Gam[k]
        Gam[k + 1, :, k] += B
    U = np.zeros((n, W.shape[1]))
    for axis in range(W.shape[1]):
        x0 = np.array([W[0, axis], 0.0, 0.0])
        rows, rhs = [], []
        for i, k in enumerate(steps):
            q = [weights.position_per_mm2]
            ref = [W[i, axis]]
            if stops[i]:
                q += [weights.velocity_s2_per_mm2, weights.acceleration_s4_per_mm2]
                ref += [0.0, 0.0]
            for c, (qc, rc) in enumerate(zip(q, ref)):
                rows.append(np.sqrt(qc) * Gam[k, c])
                rhs.append(np.sqrt(qc) * (rc - Phi[k, c] @ x0))
        rows.extend(np.sqrt(weights.jerk_s5_per_mm2 * dt) * np.eye(n))
        rhs.extend(np.zeros(n))
        U[:, axis] = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    X = np.einsum("kcn,na->kca", Gam, U) + np.einsum(
        "kcd,da->kca", Phi, np.stack([W[0], np.zeros(W.shape[1]), np.zeros(W.shape[1])])
    )
    return U, X


@pytest.mark.parametrize("stops", [[True, True, True, True], [True, False, True, True]])
def test_lqt_equals_least_squares(stops):
    W = np.array([[0.0, 10.0], [30.0, -5.0], [45.0, 20.0], [40.0, 0.0]])
    times = [0.0, 0.12, 0.25, 0.4]
    weights = LQTWeights()
    res = track_waypoints(W, times, stops=stops, weights=weights)
    U, X = _brute_force(W, res.waypoint_steps, stops, weights, 1 / res.rate_hz)
    scale = np.abs(U).max()
    assert np.abs(res.jerk_mm_s3 - U).max() < 1e-8 * scale
    assert np.abs(res.p_mm - X[:, 0, :]).max() < 1e-8
    assert np.abs(res.v_mm_s - X[:, 1, :]).max() < 1e-7


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_lqt_equals_least_squares_on_random_problems(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(2, 5))
    W = rng.uniform(-100, 100, (m, 3))
    steps = np.concatenate([[0], np.cumsum(rng.integers(3, 15, m - 1))])
    stops = rng.random(m) < 0.7
    stops[-1] = True
    weights = LQTWeights(position_per_mm2=10 ** rng.uniform(-1, 1), jerk_s5_per_mm2=10 ** rng.uniform(-13, -10))
    res = track_waypoints(W, steps / 100.0, stops=stops, weights=weights)
    U, X = _brute_force(W, res.waypoint_steps, stops, weights, 0.01)
    assert np.abs(res.jerk_mm_s3 - U).max() <= 1e-7 * max(np.abs(U).max(), 1.0)
    assert np.abs(res.p_mm - X[:, 0, :]).max() < 1e-7


def test_bad_times_are_refused():
    with pytest.raises(ValueError, match="increase"):
        track_waypoints(PICK[:3], [0.0, 0.5, 0.5])
    with pytest.raises(ValueError, match="t = 0"):
        track_waypoints(PICK[:2], [0.1, 0.5])
