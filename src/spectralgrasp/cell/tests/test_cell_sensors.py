"""What the loop sees through: the RGB render, and real perception driving the loop."""

import numpy as np
import pytest

from spectralgrasp.cell.layout import CellLayout, fibre_bins
from spectralgrasp.cell.sensors import RgbScanner, binned_vnir
from spectralgrasp.world.scenes import make_scene


def test_rgb_scanner_renders_the_scene_on_the_cube_grid():
    scene = make_scene(seed=3, n_pieces=2, dyes=("white",))
    img, t = RgbScanner(seed=0, pixel_mm=2.0)(scene)
    h, w, b = img.reflectance.shape
    assert b == 3 and img.valid.shape == (h, w) and t > 0
    assert img.pixel_mm == pytest.approx((2.0, 2.0))
    gt = scene.ground_truth(img.x_mm, img.y_mm)
    cloth, table = img.reflectance[gt.instance_id >= 0].mean(), img.reflectance[gt.instance_id < 0].mean()
    assert cloth > table + 0.1  # white cloth on a grey table


def test_binned_camera_keeps_the_optics_and_pixels():
    from spectralgrasp.sim.rig import VNIR

    cam = binned_vnir()
    assert cam.width_px == VNIR.width_px and cam.image_rows == VNIR.image_rows and cam.n_bands == VNIR.n_bands // 8
    assert cam.full_well_e == 8 * VNIR.full_well_e


@pytest.mark.slow
def test_perception_drives_the_loop_on_rgb_renders():
    pytest.importorskip("spectralgrasp.perception.pipeline")
    from spectralgrasp.cell.loop import ScanFeed, run_sorting
    from spectralgrasp.cell.pick import KinematicToolExecutor
    from spectralgrasp.cell.sensors import PerceptionPerceiver
    from spectralgrasp.cell.sim_cell import SimCell
    from spectralgrasp.perception.baselines import GaussianPixelClassifier
    from spectralgrasp.world import materials

    scene = make_scene(seed=8, n_pieces=3, fibres=("wool", "silk", "linen"), dyes=("yellow", "blue", "white"))
    scanner = RgbScanner(seed=1)
    img, _ = scanner(scene)
    gt = scene.ground_truth(img.x_mm, img.y_mm)
    labels = tuple(materials.CLASS_NAMES)
    ok = gt.class_id >= 0
    clf = GaussianPixelClassifier(n_components=None, log_input=True).fit(img.reflectance[ok], gt.class_id[ok], labels)
    bins = fibre_bins(CellLayout())
    cell = SimCell(scene)
    cell.settle(0.2)
    res = run_sorting(
        cell, PerceptionPerceiver(clf, bins), KinematicToolExecutor(cell.layout), bins, scanner=scanner, feed=ScanFeed()
    )
    assert res.accounted_for and len(res.pieces) == 3 and res.scans >= 2
    assert res.n_success >= 1  # real perception picked and placed at least one piece by its label


@pytest.mark.slow  # the simulator's numba kernels compile on first use (~15 s)
def test_hsi_scanner_records_references_once_and_reports_sweep_time():
    from spectralgrasp.cell.sensors import HsiScanner
    from spectralgrasp.sim.rig import QUICK

    scene = make_scene(seed=4, n_pieces=2)
    s = HsiScanner(seed=0, camera=QUICK)
    cube1, t1 = s(scene)
    cube2, t2 = s(scene)
    assert cube1.reflectance.shape[2] == QUICK.n_bands and s.n_scans == 2
    assert 0 < t2 < t1  # the first scan also recorded the darks and the white sweep
    np.testing.assert_allclose(cube1.x_mm, cube2.x_mm)


def _obj(oid, mask, label="wool", covered_by=(), suction=()):
    from spectralgrasp.perception.types import DetectedObject

    return DetectedObject(
        object_id=oid,
        label=label,
        confidence=0.9 if label else 0.3,
        class_scores={},
        mask=mask,
        area_mm2=float(mask.sum()),
        centroid_mm=(0.0, 0.0),
        axes_rad=0.0,
        axis_lengths_mm=(1.0, 1.0),
        bbox_mm=(0, 0, 1, 1),
        covered=bool(covered_by),
        suction=suction,
        covered_by=tuple(covered_by),
    )


def _perception(objects, labels):
    from spectralgrasp.perception.objects import Grid
    from spectralgrasp.perception.pipeline import Perception
    from spectralgrasp.perception.types import PickDecision

    grid = Grid(np.arange(labels.shape[1], dtype=float), np.arange(labels.shape[0], dtype=float))  # 1 mm pixels
    return Perception(
        tuple(objects), PickDecision(None, None, None, None, "nothing to pick: all left"), labels, grid, {}
    )


def test_last_resort_tries_a_covered_piece_clear_of_its_cover_then_a_partial_footprint():
    from spectralgrasp.cell.sensors import PerceptionPerceiver
    from spectralgrasp.perception.types import SuctionCandidate

    bins = {"wool": "bin_wool", "silk": "bin_silk"}
    labels = np.zeros((60, 120), np.int32)
    narrow = np.zeros_like(labels, bool)
    narrow[10:32, 5:60] = True  # 22 mm wide: max clearance ~11 mm, no room for the 30 mm cup
    labels[narrow] = 1
    tiny = np.zeros_like(labels, bool)
    tiny[40:50, 5:40] = True  # 10 mm wide: ~5 mm clearance, below 0.6 x 15 mm
    labels[tiny] = 2
    under = np.zeros_like(labels, bool)
    under[5:55, 70:118] = True
    labels[under] = 3
    abstained = np.zeros_like(labels, bool)
    perc = PerceptionPerceiver(classifier=None, bins=bins, cup_radius_mm=15.0, last_resort=True)
    fit = (SuctionCandidate(xy_mm=(95.0, 30.0), score=17.0, clearance_mm=17.0, footprint_fits=True),)
    objs = [
        _obj(1, narrow, "silk"),
        _obj(2, tiny),
        _obj(3, under, covered_by=(9,), suction=fit),
        _obj(4, abstained, None),
    ]
    d = perc._last_resort(_perception(objs, labels), ())
    assert d.object_id == 3 and d.suction_xy_mm == (95.0, 30.0) and d.bin_name == "bin_wool"
    assert "under another piece" in d.reason
    # that spot's retries used up: the partial footprint of the narrow piece, at its widest point
    d = perc._last_resort(_perception(objs, labels), ((95.0, 31.0),))
    assert d.object_id == 1 and d.bin_name == "bin_silk" and "partial footprint" in d.reason
    x, y = d.suction_xy_mm
    assert 10 <= y <= 31 and narrow[int(y), int(x)]
    # nothing left worth a try: the tiny piece alone has too little room, and abstentions are never tried
    assert perc._last_resort(_perception([objs[1], objs[3]], labels), ()) is None


def test_the_loop_gets_a_last_resort_pick_unless_turned_off(monkeypatch):
    from spectralgrasp.cell import sensors
    from spectralgrasp.cell.sensors import PerceptionPerceiver

    labels = np.zeros((40, 60), np.int32)
    narrow = np.zeros_like(labels, bool)
    narrow[5:27, 5:55] = True
    labels[narrow] = 1
    p = _perception([_obj(1, narrow)], labels)
    monkeypatch.setattr(sensors, "perceive", lambda *a, **k: p)
    bins = {"wool": "bin_wool"}
    _, d = PerceptionPerceiver(None, bins, last_resort=False)(cube=None)
    assert d.object_id is None  # turned off: stop, as the decider says
    _, d = PerceptionPerceiver(None, bins)(cube=None)  # the default
    assert d.object_id == 1 and d.bin_name == "bin_wool"
