"""The Bernoulli cup in the simulated cell: what physics does with a good and a bad cup point."""

import numpy as np
import pytest

from spectralgrasp.cell.cup import CupParams, PlateState, cup_forces
from spectralgrasp.cell.pick import KinematicToolExecutor, PickSettings
from spectralgrasp.cell.sim_cell import SimCell, SimSuctionCup, scene_with_poses
from spectralgrasp.errors import DeviceError
from spectralgrasp.world.scenes import SceneConfig, make_scene

FLAT = SceneConfig(fold_probability=0.0)


def _pair(gap_mm: float):
    """Two unfolded pieces side by side along x, `gap_mm` apart (edge to edge, approximately)."""
    s = make_scene(seed=5, n_pieces=2, dyes=("black",), config=FLAT)
    a, b = s.pieces
    half = 26.0
    return scene_with_poses(
        s, {a.sample_id: (-half - gap_mm / 2, 0.0, 0.0), b.sample_id: (half + gap_mm / 2, 0.0, 0.0)}
    )


def _stack():
    s = make_scene(seed=6, n_pieces=2, dyes=("black",), config=FLAT)
    a, b = s.pieces
    return scene_with_poses(s, {a.sample_id: (0.0, 0.0, 0.0), b.sample_id: (4.0, 3.0, 0.3)})


def _pick(cell, xy, bin_name="wool", **kw):
    ex = KinematicToolExecutor(cell.layout, **kw)
    return ex.execute(cell, xy, bin_name)


def test_good_point_lifts_the_piece_and_not_its_neighbour():
    scene = _pair(gap_mm=12.0)
    cell = SimCell(scene)
    cell.settle(0.2)
    a, b = scene.pieces
    before_b = cell.piece_state(b.sample_id).xyz_mm.copy()
    r = _pick(cell, (a.x_mm, a.y_mm))
    cell.settle(0.3)
    assert r.carried == (a.sample_id,)
    assert cell.where(a.sample_id) == "bin:wool"
    assert cell.where(b.sample_id) == "table"
    assert np.linalg.norm(cell.piece_state(b.sample_id).xyz_mm - before_b) < 1.0


def test_bad_point_between_two_pieces_drags_or_takes_both():
    scene = _pair(gap_mm=6.0)
    cell = SimCell(scene)
    cell.settle(0.2)
    a, b = scene.pieces
    before = {p.sample_id: cell.piece_state(p.sample_id).xyz_mm.copy() for p in scene.pieces}
    _pick(cell, (0.0, 0.0))  # the cup over the gap: a sliver of each piece under it
    cell.settle(0.3)
    moved = [s for s in before if np.linalg.norm(cell.piece_state(s).xyz_mm - before[s]) > 3.0]
    in_bin = [s for s in before if cell.where(s) == "bin:wool"]
    # physics decides: neither piece is cleanly taken alone
    assert len(in_bin) != 1 or len(moved) == 2
    assert moved, "a cup pulling on two slivers must disturb at least one piece"


def test_point_off_the_piece_misses_it():
    scene = _pair(gap_mm=40.0)
    cell = SimCell(scene)
    cell.settle(0.2)
    a, _ = scene.pieces
    r = _pick(cell, (a.x_mm - 45.0, a.y_mm))  # beside the piece, only air under the cup
    cell.settle(0.3)
    assert r.carried == ()
    assert cell.where(a.sample_id) == "table"


def test_gradual_descent_takes_the_top_ply_only_but_pressing_down_takes_two():
    scene = _stack()
    low, top = scene.pieces
    cell = SimCell(scene)
    cell.settle(0.3)
    r = _pick(cell, (2.0, 1.5))
    assert r.carried == (top.sample_id,)
    # the same stack, but the cup pushed to the table with the suction on (descent not stopped)
    cell2 = SimCell(scene)
    cell2.settle(0.3)
    cell2.part_present = lambda: False  # a broken part-present switch: the descent never stops early
    r2 = _pick(cell2, (2.0, 1.5), settings=PickSettings(standoff_mm=1.0))  # pressed onto the pile
    assert set(r2.carried) == {low.sample_id, top.sample_id}


def test_released_piece_falls_where_physics_puts_it():
    scene = _pair(gap_mm=30.0)
    cell = SimCell(scene)
    cell.settle(0.2)
    a, _ = scene.pieces
    cup = SimSuctionCup(cell)
    with pytest.raises(DeviceError):
        cup.activate()
    cup.connect()
    for z in np.linspace(150.0, 3.0, 60):
        cell.move_cup_to((a.x_mm, a.y_mm, z))
        if z < 20.0 and not cup.is_active():
            cup.activate()
        cell.control_step()
        if cup.part_present():
            break
    assert cup.is_active() and cup.part_present()
    for x in np.linspace(a.x_mm, 0.0, 40):  # over an empty part of the table, then let go
        cell.move_cup_to((x, 120.0, 100.0))
        cell.control_step()
    cup.release()
    assert not cup.is_active()
    cell.settle(0.6)
    s = cell.piece_state(a.sample_id)
    assert cell.where(a.sample_id) == "table" and abs(s.xyz_mm[1] - 120.0) < 30.0 and s.xyz_mm[2] < 3.0


def test_cup_forces_pull_the_top_ply_harder_than_the_one_below():
    params = CupParams()
    sq = np.array([[-25.0, -25.0], [25.0, -25.0], [25.0, 25.0], [-25.0, 25.0]])
    low = PlateState(0, np.array([0.0, 0.0, 0.25]), np.eye(3), sq, 0.25, 36.0)
    top = PlateState(1, np.array([0.0, 0.0, 0.75]), np.eye(3), sq, 0.25, 36.0)
    f = cup_forces(params, np.array([0.0, 0.0, 3.0]), [low, top], set())
    assert f.force_n[1] > 50 * f.force_n[0] > 0
    assert f.top_area_fraction[1] == 1.0 and f.top_area_fraction[0] == 0.0
    far = cup_forces(params, np.array([0.0, 0.0, 40.0]), [low, top], set())
    assert not far.force_n
