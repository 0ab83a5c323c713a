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
    res = run_sorting(cell, PerceptionPerceiver(clf, bins), KinematicToolExecutor(cell.layout), bins,
                      scanner=scanner, feed=ScanFeed())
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
