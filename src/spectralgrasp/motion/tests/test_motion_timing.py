"""Limit checks, the minimum-jerk segment-time rule, and ruckig's time-optimal segments."""

import math

import numpy as np
import pytest

from spectralgrasp.motion.timing import (
    CartesianLimits,
    JointLimits,
    check_cartesian,
    check_joints,
    ruckig_segment,
    segment_time_s,
)

LIMITS = CartesianLimits(velocity_mm_s=1000.0, acceleration_mm_s2=5000.0, jerk_mm_s3=100000.0)


def _quintic_peaks(d, T, n=20001):
    # Sampled (not closed-form) peaks of the minimum-jerk profile d (10s^3 - 15s^4 + 6s^5), s = t/T.
    s = np.linspace(0, 1, n)
    v = d / T * (30 * s**2 - 60 * s**3 + 30 * s**4)
    a = d / T**2 * (60 * s - 180 * s**2 + 120 * s**3)
    j = d / T**3 * (60 - 360 * s + 360 * s**2)
    return np.abs(v).max(), np.abs(a).max(), np.abs(j).max()


@pytest.mark.parametrize("d", [2.0, 40.0, 150.0, 600.0])
def test_segment_time_is_the_shortest_minimum_jerk_time_within_limits(d):
    T = segment_time_s(d, LIMITS, min_segment_s=0.0)
    peaks = np.array(_quintic_peaks(d, T))
    lims = np.array([LIMITS.velocity_mm_s, LIMITS.acceleration_mm_s2, LIMITS.jerk_mm_s3])
    assert np.all(peaks <= lims * (1 + 1e-6))
    assert np.max(peaks / lims) > 0.999  # one of them binds: no faster time would do


def test_ruckig_segment_is_time_optimal_within_limits_and_ends_at_rest():
    start, end = np.array([300.0, 0.0, 150.0]), np.array([200.0, -250.0, 120.0])
    p, v, a, j, T = ruckig_segment(start, end, LIMITS)
    assert np.allclose(p[0], start) and np.allclose(p[-1], end)
    assert np.allclose(v[[0, -1]], 0.0) and np.allclose(a[[0, -1]], 0.0, atol=1e-6)
    rep = check_cartesian(v, a, j, LIMITS, 0.01)
    assert rep.ok, rep.describe()
    # Straight line: every sample on the segment.
    u = (end - start) / np.linalg.norm(end - start)
    off = (p - start) - ((p - start) @ u)[:, None] * u
    assert np.abs(off).max() < 1e-9
    # Time-optimal: shorter than the smooth minimum-jerk time for the same limits.
    assert T < segment_time_s(np.linalg.norm(end - start), LIMITS)


def test_joint_check_finds_the_joint_and_time_of_a_violation():
    dt = 0.01
    t = np.arange(0, 1.0, dt)
    q = np.zeros((t.size, 6))
    speed = JointLimits().velocity_rad_s[2] * 1.5  # J3 at 1.5 x its top speed between 0.4 and 0.6 s
    q[:, 2] = np.interp(t, [0, 0.4, 0.6, 1.0], [0, 0, speed * 0.2, speed * 0.2])
    rep = check_joints(q, dt, JointLimits(acceleration_rad_s2=(1e6,) * 6))
    assert not rep.ok and rep.worst == "velocity" and rep.worst_index == 2
    assert rep.ratio["velocity"] == pytest.approx(1.5, rel=1e-6)
    assert 0.4 <= rep.worst_time_s <= 0.6
    assert "J3" in rep.describe("joint")


def test_stretch_factor_brings_a_path_within_limits():
    dt = 0.01
    W = (0.0, 200.0)
    T = 0.2  # far too fast for 200 mm
    n = round(T / dt)
    s = np.arange(n + 1) / n
    p = W[0] + (W[1] - W[0]) * (10 * s**3 - 15 * s**4 + 6 * s**5)

    def report(T):
        n = round(T / dt)
        s = np.arange(n + 1) / n
        v = (W[1] - W[0]) / T * (30 * s**2 - 60 * s**3 + 30 * s**4)
        a = (W[1] - W[0]) / T**2 * (60 * s - 180 * s**2 + 120 * s**3)
        j = (W[1] - W[0]) / T**3 * (60 - 360 * s + 360 * s**2)
        pad = np.zeros((n + 1, 2))
        return check_cartesian(np.c_[v, pad], np.c_[a, pad], np.c_[j, pad][:-1], LIMITS, dt)

    rep = report(T)
    assert not rep.ok and p[-1] == pytest.approx(200.0)
    c = rep.stretch()
    assert c > 1 and report(math.ceil(T * c / dt) * dt).ok
