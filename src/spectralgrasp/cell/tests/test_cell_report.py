"""The run's HTML report and rerun recording."""

from spectralgrasp.cell.layout import CellLayout, fibre_bins
from spectralgrasp.cell.loop import ScanFeed, run_sorting
from spectralgrasp.cell.oracle import OraclePerceiver, ground_truth_objects
from spectralgrasp.cell.pick import KinematicToolExecutor
from spectralgrasp.cell.report import CellRun, write_report, write_rerun
from spectralgrasp.cell.sensors import rgb_grid
from spectralgrasp.cell.sim_cell import SimCell
from spectralgrasp.world.scenes import make_scene


def test_report_page_and_recording(tmp_path):
    import numpy as np

    scene = make_scene(seed=12, n_pieces=2, dyes=("yellow",))
    cell = SimCell(scene)
    bins = fibre_bins(CellLayout())
    before = cell.render("top", 160, 120)
    feed = ScanFeed()
    res = run_sorting(
        cell,
        OraclePerceiver(lambda: feed.scene, bins, grid_mm=2.0),
        KinematicToolExecutor(cell.layout),
        bins,
        feed=feed,
    )
    x, y = rgb_grid(2.0)
    objs = ground_truth_objects(scene, x, y, 15.0)
    run = CellRun(
        "test run",
        res,
        cell.layout,
        bins,
        "oracle",
        "kinematic",
        pseudo_rgb=np.full((y.size, x.size, 3), 90, np.uint8),
        grid_mm=(x, y),
        objects=objs,
        renders={"before": before, "after": cell.render("top", 160, 120)},
        timings_s={"sort": 1.0},
    )
    page = write_report(tmp_path / "r", run)
    text = page.read_text()
    assert "2 of 2 pieces in their material" in text and "Outcome per material" in text
    for name in ("pseudo_rgb.png", "objects.png", "render_0.png", "render_1.png", "arm_path.png"):
        assert (tmp_path / "r" / name).stat().st_size > 500 and name in text
    rrd = write_rerun(tmp_path / "run.rrd", run)
    assert rrd.stat().st_size > 1000
    assert not [p for p in (tmp_path / "r").iterdir() if p.name.startswith(".")]
