"""Benchmark `cell_throughput`: picks per hour of SIMULATED time, and the simulation's real-time factor.

One batch of 13 black pieces (discrete layout, the sorting experiment's batch) sorted by the loop
with the simulated MZ04-class arm at its real joint limits (motion.timing: catalogue joint speeds,
assumed accelerations; Cartesian planning limits 1000 mm/s, 5000 mm/s^2), the Bernoulli cup and the
physics. Perception is the ground-truth oracle with `perceive_time_s` = 0 and the scan is the
simulated PRISM's scene sweep time (LoopConfig.scan_time_s, 2.4 s), overlapped with the arm's move
to the bin: the figure is the cell's mechanical throughput; add perception's time per pick
(`decision_per_pick`) for the whole cell. Target (issue 8): >= 600 picks per hour.

Real-time factor: simulated seconds per wall second of the pick execution alone (physics, cup,
IK and LQT planning), on this machine.
"""

from __future__ import annotations

import time
from typing import Any

from spectralgrasp.bench import benchmark

TARGET_PICKS_PER_HOUR = 600.0


@benchmark("cell_throughput")
def cell_throughput(pieces: int = 13, seed: int = 7) -> dict[str, Any]:
    from spectralgrasp.cell.arm_executor import ArmExecutor
    from spectralgrasp.cell.layout import fibre_bins
    from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
    from spectralgrasp.cell.oracle import OraclePerceiver
    from spectralgrasp.cell.sim_robot import arm_cell
    from spectralgrasp.world.scenes import make_scene

    scene = make_scene(seed=seed, layout="discrete", n_pieces=pieces, dyes=("black",))
    t0 = time.perf_counter()
    cell = arm_cell(scene)
    build_s = time.perf_counter() - t0
    cell.settle(0.3)
    bins = fibre_bins(cell.layout)
    feed = ScanFeed()
    t0 = time.perf_counter()
    res = run_sorting(
        cell,
        OraclePerceiver(lambda: feed.scene, bins, grid_mm=2.0),
        ArmExecutor(cell),
        bins,
        feed=feed,
        config=LoopConfig(perceive_time_s=0.0),
    )
    wall = time.perf_counter() - t0
    picks = [r for r in res.picks if r.ok]
    arm_sim_s = sum(r.duration_s for r in picks)
    pick_wall_s = res.timings_s.get("pick_s", 0.0)
    return {
        "median_s": wall,
        "min_s": wall,
        "max_s": wall,
        "runs": 1,
        "pieces": pieces,
        "picks": len(picks),
        "in_their_bins": res.n_success,
        "picks_per_hour": round(res.picks_per_hour, 1),
        "target_picks_per_hour": TARGET_PICKS_PER_HOUR,
        "meets_target": res.picks_per_hour >= TARGET_PICKS_PER_HOUR,
        "sim_time_s": round(res.sim_time_s, 2),
        "arm_time_per_pick_s": round(arm_sim_s / max(1, len(picks)), 3),
        "real_time_factor": round(arm_sim_s / pick_wall_s, 3) if pick_wall_s > 0 else None,
        "max_tracking_error_mm": round(max((r.tracking_error_mm for r in picks), default=0.0), 2),
        "model_build_s": round(build_s, 3),
        "wall_s": round(wall, 2),
    }
