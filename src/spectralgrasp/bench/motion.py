"""Benchmark `lqt_pick_trajectory`: one pick of the sorting cell at 100 Hz.

The pick (start -> above -> grip (cup on, 0.3 s) -> lift -> transit -> release (cup off, 0.3 s) ->
retreat, from `motion.trajectory.pick_waypoints`) is planned as the cell plans it. Timed separately
(median over the runs):
  - the LQT alone (`lqt.track_waypoints`: Riccati backward pass + rollout over the whole horizon),
    the figure the issue's target (<= 2 ms) is about;
  - the IK of every sample (mink, warm-started from the previous sample), per sample and in all;
  - the whole `plan_pick` (IK of the waypoints, LQT, limit checks, IK per sample).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from spectralgrasp.bench import benchmark, timed

TARGET_S = 0.002
START, PICK, RELEASE = (300.0, 0.0, 150.0), (350.0, 80.0, 10.0), (200.0, -300.0, 120.0)


@benchmark("lqt_pick_trajectory")
def lqt_pick_trajectory(runs: int = 20) -> dict[str, Any]:
    from spectralgrasp.motion.kinematics import DEFAULT_WORKSPACE, READY_Q_RAD, _solver
    from spectralgrasp.motion.lqt import track_waypoints
    from spectralgrasp.motion.trajectory import lqt_schedule, pick_waypoints, plan_pick

    plan = pick_waypoints(START, PICK, RELEASE)
    points, times, stops = lqt_schedule(plan.waypoints_mm, plan.dwell_s, stops=plan.stops)
    result = timed(lambda: track_waypoints(points, times, stops), runs=runs, warmup=2)  # warm-up: numba load
    path = track_waypoints(points, times, stops)

    ik = _solver(100.0, DEFAULT_WORKSPACE)
    q0 = ik.solve(path.p_mm[0], 0.0, READY_Q_RAD).q

    def ik_all():
        q = q0
        for p in path.p_mm:
            q = ik.solve(p, 0.0, q, tol_mm=0.02).q

    ik_runs = max(3, runs // 5)
    ik_times = []
    for _ in range(ik_runs):
        t0 = time.perf_counter()
        ik_all()
        ik_times.append(time.perf_counter() - t0)
    plan_t = timed(lambda: plan_pick(START, PICK, RELEASE), runs=ik_runs, warmup=1)
    traj = plan_pick(START, PICK, RELEASE)
    n = path.p_mm.shape[0]
    ik_med = statistics.median(ik_times)
    result.update(
        what="LQT alone (Riccati + rollout, 3 axes) for one pick",
        samples=int(n),
        horizon_s=float(path.t_s[-1]),
        waypoints=int(points.shape[0]),
        rate_hz=path.rate_hz,
        target_s=TARGET_S,
        meets_target=bool(result["median_s"] <= TARGET_S),
        ik_all_samples_median_s=ik_med,
        ik_per_sample_median_s=ik_med / n,
        plan_pick_median_s=plan_t["median_s"],
        pick_duration_s=traj.duration_s,
        max_waypoint_error_mm=float(path.waypoint_error_mm(points).max()),
    )
    return result
