"""The sorting loop on the real drivers (TcpRobot over SGARM/1, ModbusSuctionCup over pymodbus), real
sockets on loopback, against the loopback rig (cell.hil): an SGARM/1 controller whose arm is the
MuJoCo arm, a Modbus relay whose coil is the MuJoCo cup's valve. Faults are injected at the far
end of the wire, where a real cell's would come from."""

import threading
import time

import numpy as np
import pytest

from spectralgrasp.cell.hil import loopback_rig
from spectralgrasp.cell.layout import CellLayout, fibre_bins
from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
from spectralgrasp.cell.oracle import OraclePerceiver
from spectralgrasp.cell.safety import Safety, SafetyLimits
from spectralgrasp.devices.robot import RobotAction
from spectralgrasp.world.scenes import make_scene

BINS = fibre_bins(CellLayout())
SAFE = (*CellLayout().ready_xy_mm, CellLayout().transit_height_mm)


def _scene(n, seed=11):
    return make_scene(seed=seed, layout="discrete", n_pieces=n, dyes=("black",))


def _sort(rig, max_resumes=3, max_cycles=None):
    feed = ScanFeed()
    safety = Safety(rig.cell, limits=SafetyLimits(**{**rig.cell.limits.__dict__, "max_resumes": max_resumes}))
    res = run_sorting(
        rig.cell,
        OraclePerceiver(lambda: feed.scene, BINS, grid_mm=4.0),
        rig.executor,
        BINS,
        feed=feed,
        config=LoopConfig(max_cycles=max_cycles),
        safety=safety,
    )
    return res, safety


def _when(cond, action, timeout_s=60.0):
    """Run `action` once `cond()` holds (polled from a thread): a fault injected mid-motion."""

    def watch():
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if cond():
                action()
                return
            time.sleep(0.001)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    return th


def test_the_rig_controller_is_the_mz04_arm_behind_sgarm1():
    from spectralgrasp.motion.arm import JOINT_LIMITS_RAD, JOINT_SPEED_LIMITS_RAD_S
    from spectralgrasp.motion.kinematics import forward_tool_mm

    with loopback_rig(_scene(1)) as rig:
        r = rig.robot
        np.testing.assert_allclose(r.q_min_rad, JOINT_LIMITS_RAD[:, 0], atol=1e-8)
        np.testing.assert_allclose(r.v_max_rad_s, JOINT_SPEED_LIMITS_RAD_S, atol=1e-8)
        obs = r.get_observation()
        # the state's tool point is the MuJoCo arm's, and the planner's kinematics agree with it
        np.testing.assert_allclose(
            obs.tool_xyz_mm, forward_tool_mm(obs.joint_positions_rad, tool_length_mm=rig.raw.tool_length_mm), atol=0.5
        )
        np.testing.assert_allclose(rig.raw.layout.base_to_table(obs.tool_xyz_mm), rig.world.cup_face_mm(), atol=0.01)
        assert obs.timestamp_s == pytest.approx(
            rig.world.time_s, abs=0.05
        )  # the controller's clock is the simulation's
        q = obs.joint_positions_rad.copy()
        q[0] = 3.2  # J1 beyond +-170 deg: the controller refuses it, whatever the client sends
        r.send_action(RobotAction(q))
        time.sleep(0.05)
        assert r.get_observation().in_fault and "LIMIT J1" in r.fault_reason()
        r.reset()
        assert not r.get_observation().in_fault
        # the relay's coil is the cup's valve; its input 0 the part-present switch
        rig.cup.activate()
        assert rig.world.suction_on and rig.cup.is_active() and not rig.cup.part_present()
        rig.cup.release()
        assert not rig.world.suction_on


def test_the_loop_on_the_real_drivers_sorts_every_piece_into_its_bin():
    with loopback_rig(_scene(2)) as rig:
        res, safety = _sort(rig)
        n_set = rig.controller.setpoints_received
    assert not safety.faults, safety.faults
    assert res.stop_reason == "nothing to pick: no pieces seen" and res.accounted_for
    assert res.n_success == 2 and all(p.where == f"bin:{BINS[p.fibre]}" for p in res.pieces)
    assert [len(r.carried) for r in res.picks] == [1, 1]
    assert all(0.0 < r.tracking_error_mm < 25.0 for r in res.picks)
    assert n_set > 500  # streamed at 100 Hz over the socket: a pick is ~3.5 s of motion


@pytest.mark.slow
def test_the_loop_sorts_four_pieces_on_a_free_running_controller_clock():
    # the controller steps on its own wall-clock period (a real controller), not on each set-point
    with loopback_rig(_scene(4, seed=3), lockstep=False, time_scale=1.0) as rig:
        res, safety = _sort(rig)
    assert not safety.faults, safety.faults
    assert res.accounted_for and res.n_success == 4 and res.stop_reason == "nothing to pick: no pieces seen"


def test_a_muted_controller_times_out_and_the_cell_ends_safe():
    with loopback_rig(_scene(2)) as rig:
        ctl = rig.controller
        _when(lambda: ctl.setpoints_received >= 200, lambda: ctl.set_faults(mute=True))  # mid-pick 0
        res, safety = _sort(rig)
        cup_coil = rig.relay.state  # the relay still answers: the valve was switched off over Modbus
        valve_on = rig.world.suction_on
    assert len(safety.faults) == 1
    f = safety.faults[0]
    assert f["cause"] == "device timeout" and f["during"] == "pick 0" and f["safe"] and not f["resumed"], f
    assert "no state" in f["error"] or "did not return" in f["error"]
    assert any(s.startswith("cup off (valve read back off)") for s in f["steps"]) and not valve_on
    assert any(s.startswith("arm stopped where it is") for s in f["steps"]), f["steps"]
    assert cup_coil.writes >= 2
    assert res.stop_reason.startswith("fault (device timeout) during pick 0")
    assert len(res.pieces) == 2 and res.accounted_for  # every piece has its outcome (none in a bin yet)
    assert all(not p.success for p in res.pieces)
    # the piece on the cup when the arm froze fell when the valve closed (it does not hang in the
    # air: SimCell wakes a released piece that MuJoCo had put to sleep with the still arm)
    assert [r.carried for r in res.picks] == [()] and rig.raw.held_ids() == ()
    assert all(p.where != "moving" for p in res.pieces), [(p.sample_id, p.where) for p in res.pieces]


def test_a_modbus_exception_mid_pick_ends_safe_then_resumes_and_sorts_everything():
    with loopback_rig(_scene(2)) as rig:
        # coil writes: pick 0 switches on (x2, at the approach and before the descent) and off; the
        # 4th write is pick 1's cup-on above its piece: the board answers it with exception 4
        rig.relay.state.exception_on_write = 4
        res, safety = _sort(rig)
    assert len(safety.faults) == 1
    f = safety.faults[0]
    assert f["cause"] == "device error" and f["during"] == "pick 1" and f["safe"] and f["resumed"], f
    assert "Modbus exception 4 (SERVER DEVICE FAILURE)" in f["error"]
    assert any(s.startswith("cup off (valve read back off)") for s in f["steps"])
    assert "arm at the safe pose (ready, out of the field of view)" in f["steps"]
    np.testing.assert_allclose(f["tool_mm"], SAFE, atol=3.0)
    assert res.accounted_for and res.n_success == 2 and res.stop_reason == "nothing to pick: no pieces seen"


def test_a_blocked_joint_is_caught_through_the_wire_and_ends_safe():
    with loopback_rig(_scene(2)) as rig:
        ctl = rig.controller
        _when(lambda: ctl.setpoints_received >= 20, lambda: ctl.set_faults(stall_joint=1))  # J2 blocked, mid-move
        res, safety = _sort(rig, max_resumes=0)
        valve_on = rig.world.suction_on
    f = safety.faults[0]
    # caught by the tracking check on the way (the tool lags its set-point by 25 mm) or, where the
    # lag stays smaller, by the goal check at the end of the motion
    assert (f["cause"], f["error"].split(": ")[1][:18]) in (
        ("device error", "the arm does not r"),
        ("device timeout", "goal not reached"),
    ), f
    assert f["during"] == "pick 0" and f["safe"] and not f["resumed"], f
    assert any(s.startswith("cup off (valve read back off)") for s in f["steps"]) and not valve_on
    # the move to the safe pose either gets there (little J2 needed) or is stopped the same way
    assert any(s.startswith(("arm at the safe pose", "arm stopped where it is")) for s in f["steps"]), f["steps"]
    assert len(res.pieces) == 2 and res.accounted_for and res.stop_reason.startswith("fault (device error)")


def test_a_piece_dropped_in_transit_is_seen_on_the_relays_input_and_ends_safe():
    from spectralgrasp.cell.tests.test_cell_safety import _drop_in_transit

    with loopback_rig(_scene(2)) as rig:
        _drop_in_transit(rig.raw)  # the air fails once the first piece is lifted; the valve stays on
        res, safety = _sort(rig, max_resumes=0)
    f = safety.faults[0]
    # the part-present switch, read over Modbus (discrete input 0) on every set-point, went off
    assert f["cause"] == "dropped piece" and f["during"] == "pick 0" and f["safe"] and not f["resumed"], f
    assert "fell off the cup" in f["error"]
    assert "arm at the safe pose (ready, out of the field of view)" in f["steps"]
    np.testing.assert_allclose(f["tool_mm"], SAFE, atol=3.0)
    assert len(res.pieces) == 2 and res.accounted_for and not any(p.success for p in res.pieces)
