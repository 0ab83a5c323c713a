"""The sorting loop: when it stops, retries, and that every piece is accounted for."""

import dataclasses

import numpy as np

from spectralgrasp.cell.layout import CellLayout, fibre_bins
from spectralgrasp.cell.loop import FAILURE_CAUSES, LoopConfig, ScanFeed, run_sorting
from spectralgrasp.cell.oracle import OraclePerceiver
from spectralgrasp.cell.pick import KinematicToolExecutor
from spectralgrasp.cell.sim_cell import SimCell
from spectralgrasp.world.scenes import make_scene

BINS = fibre_bins(CellLayout())


def _cell(n=3, seed=11, layout="discrete"):
    scene = make_scene(seed=seed, layout=layout, n_pieces=n, dyes=("black",))
    cell = SimCell(scene)
    cell.settle(0.2)
    return scene, cell


class Wrapped:
    """The oracle, with what it reports about some pieces changed (a faulty perception)."""

    def __init__(self, feed, change):
        self.oracle = OraclePerceiver(lambda: feed.scene, BINS, grid_mm=2.0)
        self.feed = feed
        self.change = change

    def __call__(self, cube, excluded_xy_mm=()):
        from spectralgrasp.perception.decide import cell_rules, decide

        objects = [self.change(o, self.feed.scene) for o in self.oracle(cube)[0]]
        return objects, decide(objects, cell_rules(BINS), cup_radius_mm=15.0, excluded_xy_mm=excluded_xy_mm)


def _run(cell, perceiver, feed, **kw):
    return run_sorting(cell, perceiver, KinematicToolExecutor(cell.layout), BINS, feed=feed, config=LoopConfig(**kw))


def test_loop_sorts_everything_and_stops_on_the_empty_table():
    scene, cell = _cell()
    feed = ScanFeed()
    res = _run(cell, OraclePerceiver(lambda: feed.scene, BINS, grid_mm=2.0), feed)
    assert res.stop_reason == "nothing to pick: no pieces seen"
    assert res.n_success == 3 and res.accounted_for
    assert all(p.where == f"bin:{BINS[p.fibre]}" for p in res.pieces)
    assert [r.verified for r in res.picks] == ["gone"] * 3
    assert res.picks_per_hour > 0 and res.scans == 4


def test_loop_stops_on_a_piece_perception_abstains_on_and_says_so():
    scene, cell = _cell()
    feed = ScanFeed()
    bad = scene.pieces[1].sample_id

    def abstain(o, sc):
        sid = sc.pieces[o.object_id].sample_id
        return dataclasses.replace(o, label=None, reason="low confidence") if sid == bad else o

    res = _run(cell, Wrapped(feed, abstain), feed)
    assert res.stop_reason.startswith("nothing to pick: all") and "abstained" in res.stop_reason
    out = {p.sample_id: p for p in res.pieces}
    assert out[bad].cause == "abstained" and out[bad].where == "table"
    assert res.n_success == 2 and res.accounted_for


def test_misclassified_piece_goes_to_the_wrong_bin_and_is_counted_so():
    scene, cell = _cell()
    feed = ScanFeed()
    bad = scene.pieces[0]
    wrong = next(f for f in BINS if f != bad.fibre)

    def mislabel(o, sc):
        return (
            dataclasses.replace(o, label=f"{wrong}/black") if sc.pieces[o.object_id].sample_id == bad.sample_id else o
        )

    res = _run(cell, Wrapped(feed, mislabel), feed)
    out = {p.sample_id: p for p in res.pieces}
    assert out[bad.sample_id].cause == "misclassified" and out[bad.sample_id].where == f"bin:{BINS[wrong]}"
    assert res.failures()["misclassified"] == 1 and res.n_success == 2 and res.accounted_for


def test_a_missed_piece_is_retried_then_left_and_accounted_for():
    scene, cell = _cell(n=1)
    feed = ScanFeed()

    def off_the_piece(o, sc):  # suction point 60 mm beside the piece (towards the middle): only air under the cup
        s = o.suction[0]
        moved = dataclasses.replace(s, xy_mm=(s.xy_mm[0] - 60.0 * np.sign(s.xy_mm[0]), s.xy_mm[1]))
        return dataclasses.replace(o, suction=(moved,))

    res = _run(cell, Wrapped(feed, off_the_piece), feed, max_attempts=2)
    assert len(res.picks) == 2 and all(r.verified == "still there" for r in res.picks)
    assert "retries used up" in res.stop_reason
    assert res.pieces[0].cause == "missed" and res.pieces[0].where == "table" and res.accounted_for


def test_every_outcome_is_one_of_the_causes_in_a_cluttered_batch():
    scene, cell = _cell(n=4, seed=4, layout="cluttered")
    feed = ScanFeed()
    res = _run(cell, OraclePerceiver(lambda: feed.scene, BINS, grid_mm=2.0), feed)
    assert len(res.pieces) == 4 and res.accounted_for
    assert all(p.success or p.cause in FAILURE_CAUSES for p in res.pieces)
    assert res.n_success + sum(res.failures().values()) == 4


def test_a_double_pick_is_counted_for_the_ply_carried_along():
    from spectralgrasp.cell.pick import PickSettings
    from spectralgrasp.cell.sim_cell import scene_with_poses
    from spectralgrasp.world.scenes import SceneConfig

    s = make_scene(
        seed=6, n_pieces=2, fibres=("wool", "silk"), dyes=("black",), config=SceneConfig(fold_probability=0.0)
    )
    low, top = s.pieces
    assert low.fibre != top.fibre
    scene = scene_with_poses(s, {low.sample_id: (0.0, 0.0, 0.0), top.sample_id: (4.0, 3.0, 0.3)})
    cell = SimCell(scene)
    cell.settle(0.3)
    cell.part_present = lambda: False  # a broken part-present switch: the cup is pressed onto the pile
    feed = ScanFeed()
    ex = KinematicToolExecutor(cell.layout, settings=PickSettings(standoff_mm=1.0))
    res = run_sorting(cell, OraclePerceiver(lambda: feed.scene, BINS, grid_mm=2.0), ex, BINS, feed=feed)
    out = {p.sample_id: p for p in res.pieces}
    assert res.picks[0].carried and set(res.picks[0].carried) == {low.sample_id, top.sample_id}
    assert out[top.sample_id].success
    assert out[low.sample_id].cause == "double_pick" and out[low.sample_id].where == f"bin:{BINS[top.fibre]}"
    assert res.accounted_for
