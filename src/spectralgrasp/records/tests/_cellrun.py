"""A tiny sim sorting run with the recorder and the safety procedure (tests and the crash child)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from spectralgrasp.cell.layout import CellLayout, fibre_bins
from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
from spectralgrasp.cell.oracle import OraclePerceiver
from spectralgrasp.cell.pick import KinematicToolExecutor
from spectralgrasp.cell.safety import GuardedCell, Safety, SafetyLimits
from spectralgrasp.cell.sim_cell import SimCell
from spectralgrasp.world.scenes import make_scene

BINS = fibre_bins(CellLayout())


class GridScanner:
    """A stand-in for the PRISM: a coarse 'cube' on the oracle's grid (the scene's class map as bands).
    The oracle perceives from the scene; this gives the record a scan with a picture, cheaply."""

    def __init__(self, grid_mm: float = 4.0):
        x0, x1, y0, y1 = (-155.0, 155.0, -248.0, 258.0)
        self.x = np.arange(x0, x1, grid_mm) + grid_mm / 2
        self.y = np.arange(y0, y1, grid_mm) + grid_mm / 2
        self.calls = 0

    def __call__(self, scene):
        self.calls += 1
        gt = scene.ground_truth(self.x, self.y)
        c = np.asarray(gt.class_id, float)
        refl = np.stack([(c >= 0) * 0.2 + (c % 3 == k) * 0.5 for k in range(3)], -1).astype(np.float32)
        return SimpleNamespace(
            reflectance=refl,
            x_mm=self.x,
            y_mm=self.y,
            wavelength_nm=np.array([640.0, 550.0, 460.0]),
            valid=np.ones(refl.shape[:2], bool),
        ), 2.4


def tiny_run(n=3, seed=11, record_path=None, scanner=None, suction=None, cell_hook=None, safety_kw=None, **loop_kw):
    scene = make_scene(seed=seed, layout="discrete", n_pieces=n, dyes=("black",))
    raw = SimCell(scene)
    raw.settle(0.2)
    if cell_hook is not None:
        cell_hook(raw)
    cell = GuardedCell(raw, suction=suction, limits=(safety_kw or {}).get("limits", SafetyLimits()))
    recorder = None
    if record_path is not None:
        from spectralgrasp.records.writer import RunRecorder

        recorder = RunRecorder(
            record_path,
            settings={
                "perception": "oracle (ground truth)",
                "executor": "kinematic cup, no arm",
                "pieces": n,
                "seed": seed,
            },
            cell=raw,
            bins=BINS,
        )
    feed = ScanFeed()
    perceiver = OraclePerceiver(lambda: feed.scene, BINS, grid_mm=4.0 if scanner is None else 1.0)
    safety = Safety(cell, scanner, **(safety_kw or {}))
    res = run_sorting(
        cell,
        perceiver,
        KinematicToolExecutor(raw.layout),
        BINS,
        scanner=scanner,
        feed=feed,
        config=LoopConfig(**loop_kw),
        recorder=recorder,
        safety=safety,
    )
    if recorder is not None:
        recorder.close()
    return res, cell, safety
