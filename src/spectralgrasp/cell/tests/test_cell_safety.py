"""Faults end safe: each injected fault ends in the safe state, with its cause logged and every piece
accounted for; transient faults resume; workspace limits and the e-stop are honoured.

Device doubles raise the typed errors the real drivers raise (DeviceTimeout / DeviceError from the
Modbus relay, DeviceTimeout from a camera's grab, StreamError from a sweep the reconstruction
cannot use); the physics faults (a dropped piece, a stalled joint) are injected into the MuJoCo cell.
"""

import dataclasses
import time

import numpy as np
import pytest

from spectralgrasp.cell.layout import CellLayout
from spectralgrasp.cell.safety import GuardedCell, GuardedRobot, Safety, SafetyLimits, call_with_timeout
from spectralgrasp.cell.sim_cell import SimSuctionCup
from spectralgrasp.devices.robot import RobotAction
from spectralgrasp.errors import DeviceError, DeviceTimeout, EStopError, StreamError, WorkspaceError
from spectralgrasp.records.tests._cellrun import BINS, GridScanner, tiny_run

SAFE_XY = CellLayout().ready_xy_mm
TRANSIT = CellLayout().transit_height_mm


class FaultySuction:
    """A Modbus relay double: the k-th activate/release raises (or hangs), as pymodbus faults do."""

    def __init__(self, faults: dict[int, object]):
        self.faults = faults  # call number -> exception to raise, or float seconds to hang
        self.calls = 0
        self.inner = None
        self.reconnects = 0

    def bind(self, raw):
        self.inner = SimSuctionCup(raw)
        self.inner.connect()

    def connect(self):
        self.reconnects += 1

    def disconnect(self):
        pass

    def _switch(self, on):
        self.calls += 1
        f = self.faults.pop(self.calls, None)
        if isinstance(f, float):
            time.sleep(f)
        elif f is not None:
            raise f
        (self.inner.activate if on else self.inner.release)()

    def activate(self):
        self._switch(True)

    def release(self):
        self._switch(False)

    def is_active(self):
        return self.inner.is_active()

    def part_present(self):
        return self.inner.part_present()


def _run_with_suction(faults, n=3, **kw):
    dev = FaultySuction(faults)
    return (*tiny_run(n, suction=dev, cell_hook=dev.bind, **kw), dev)


def assert_safe(res, safety, cell, cause, n=3, parked=True):
    f = safety.faults[0]
    assert f["cause"] == cause and f["safe"], f
    assert any(s.startswith("cup off") for s in f["steps"]) and not cell.suction_on
    if parked:
        assert np.allclose(f["tool_mm"], [*SAFE_XY, TRANSIT], atol=2.0), f
    assert len(res.pieces) == n and res.accounted_for  # every piece has its outcome
    return f


def _timeout():
    return DeviceTimeout("modbus relay rtu+tcp://127.0.0.1:5020", "no reply to write coil 0 within 0.2 s (3 tries)")


def test_modbus_timeout_resumes_and_sorts_everything():
    res, cell, safety, dev = _run_with_suction({3: _timeout()}, n=2)  # the second pick's cup-on
    f = assert_safe(res, safety, cell, "device timeout", n=2)
    assert f["resumed"] and f["during"] == "pick 1"
    assert res.stop_reason == "nothing to pick: no pieces seen" and res.n_success == 2


def test_modbus_exception_stops_safe_when_resumes_are_used_up():
    err = DeviceError(
        "modbus relay serial:///dev/ttyUSB0", "exception response 4 (slave device failure) to write coil 0"
    )
    res, cell, safety, dev = _run_with_suction({1: err}, safety_kw={"limits": SafetyLimits(max_resumes=0)})
    f = assert_safe(res, safety, cell, "device error")
    assert not f["resumed"] and res.stop_reason.startswith("fault (device error) during pick 0")
    assert sum(p.where == "table" for p in res.pieces) == 3  # nothing moved off the table


def test_modbus_disconnect_reconnects_for_the_safe_state():
    lost = DeviceError("modbus relay rtu+tcp://127.0.0.1:5020", "connection lost")
    # the pick's cup-off at the bin fails, then the safe state's first release fails too
    res, cell, safety, dev = _run_with_suction(
        {2: lost, 3: DeviceError("modbus relay", "not connected")}, safety_kw={"limits": SafetyLimits(max_resumes=0)}
    )
    f = assert_safe(res, safety, cell, "device error")
    assert "after reconnecting" in " ".join(f["steps"]) and dev.reconnects >= 1


def test_a_hung_relay_call_times_out():
    res, cell, safety, dev = _run_with_suction(
        {1: 1.5}, safety_kw={"limits": SafetyLimits(max_resumes=0, suction_timeout_s=0.2)}
    )
    f = assert_safe(res, safety, cell, "device timeout")
    assert "did not return within 0.2 s" in f["error"]


def test_call_with_timeout_returns_values_and_raises_the_callees_error():
    assert call_with_timeout("dev", "add", lambda a, b: a + b, 2, 3, timeout_s=1.0) == 5
    with pytest.raises(ZeroDivisionError):
        call_with_timeout("dev", "div", lambda: 1 / 0, timeout_s=1.0)
    with pytest.raises(DeviceTimeout, match="dev: slow did not return"):
        call_with_timeout("dev", "slow", time.sleep, 0.5, timeout_s=0.05)
    assert call_with_timeout("dev", "after", lambda: 7, timeout_s=1.0) == 7  # a fresh worker serves the next call


class FaultyScanner(GridScanner):
    def __init__(self, fail_on: dict[int, Exception]):
        super().__init__()
        self.fail_on = fail_on

    def __call__(self, scene):
        if self.calls + 1 in self.fail_on:
            self.calls += 1
            raise self.fail_on[self.calls]
        return super().__call__(scene)


@pytest.mark.parametrize(
    "error,cause",
    [
        (DeviceTimeout("line camera arv://fake", "no frame within 1 s (frame 412 onwards dropped)"), "device timeout"),
        (StreamError("sweep 2: encoder glitch, angle jumped 0.8 rad between two samples 1 ms apart"), "scan stream"),
    ],
)
def test_scan_faults_stop_safe_and_leave_every_piece_accounted(error, cause):
    sc = FaultyScanner({2: error})  # the scan after the first pick
    res, cell, safety = tiny_run(3, scanner=sc, safety_kw={"limits": SafetyLimits(max_resumes=0)})
    f = assert_safe(res, safety, cell, cause)
    assert f["during"] == "scan 2" and res.stop_reason.startswith(f"fault ({cause}) during scan 2")
    assert res.n_success == 1 and len(res.picks) == 1


def test_a_scan_fault_resumes_with_a_rescan():
    sc = FaultyScanner({2: DeviceTimeout("line camera", "no frame within 1 s")})
    res, cell, safety = tiny_run(3, scanner=sc)
    assert safety.faults[0]["resumed"] and res.n_success == 3 and res.accounted_for


def _drop_in_transit(raw):
    """The air supply fails once the first piece is lifted: the ply falls, the valve stays on."""
    step = raw.control_step
    state = {"done": False}

    def control_step():
        step()
        if not state["done"] and raw.held and raw.cup_face_mm()[2] > 60.0:
            state["done"] = True
            raw.cup_params = dataclasses.replace(raw.cup_params, pressure_pa=0.0)
            for i in list(raw.held):
                raw.data.eq_active[raw._weld[i]] = 0
            raw.held.clear()

    raw.control_step = control_step


def test_a_dropped_piece_is_caught_and_ends_safe():
    res, cell, safety = tiny_run(3, cell_hook=_drop_in_transit, safety_kw={"limits": SafetyLimits(max_resumes=0)})
    f = assert_safe(res, safety, cell, "dropped piece")
    assert "fell off the cup" in f["error"]
    first = res.picks[0].target_sample
    assert next(p for p in res.pieces if p.sample_id == first).success is False


def test_workspace_limit_refuses_the_move_and_ends_safe():
    from spectralgrasp.motion.kinematics import Workspace

    lay = CellLayout()
    # a box that holds the table and the parking spot but not every bin
    base = np.array([lay.table_to_base((x, y, 100.0)) for x, y in [b.centre_mm for b in lay.bins]])
    ws = Workspace(x_mm=(-600.0, float(np.sort(base[:, 0])[-1]) - 1.0))

    def run():
        from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
        from spectralgrasp.cell.oracle import OraclePerceiver
        from spectralgrasp.cell.pick import KinematicToolExecutor
        from spectralgrasp.cell.sim_cell import SimCell
        from spectralgrasp.world.scenes import make_scene

        raw = SimCell(make_scene(seed=11, layout="discrete", n_pieces=4, dyes=("black",)))
        raw.settle(0.2)
        cell = GuardedCell(raw, workspace=ws)
        feed = ScanFeed()
        safety = Safety(cell)  # resumes allowed: a workspace fault is still not resumed
        res = run_sorting(
            cell,
            OraclePerceiver(lambda: feed.scene, BINS, grid_mm=4.0),
            KinematicToolExecutor(raw.layout),
            BINS,
            feed=feed,
            config=LoopConfig(),
            safety=safety,
        )
        return res, cell, safety

    res, cell, safety = run()
    f = assert_safe(res, safety, cell, "workspace limit", n=4)
    assert "outside the workspace" in f["error"] and res.stop_reason.startswith("fault (workspace limit)")
    assert not f["resumed"] and len(safety.faults) == 1


def test_estop_holds_the_arm_then_an_operator_resumes():
    from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
    from spectralgrasp.cell.oracle import OraclePerceiver
    from spectralgrasp.cell.pick import KinematicToolExecutor
    from spectralgrasp.cell.sim_cell import SimCell
    from spectralgrasp.world.scenes import make_scene

    raw = SimCell(make_scene(seed=11, layout="discrete", n_pieces=3, dyes=("black",)))
    raw.settle(0.2)
    cell = GuardedCell(raw)
    safety = Safety(cell)
    step = raw.control_step
    n = {"k": 0}

    def control_step():
        step()
        n["k"] += 1
        if n["k"] == 400:
            safety.estop("operator pressed the software e-stop")

    raw.control_step = control_step
    feed = ScanFeed()
    perceiver = OraclePerceiver(lambda: feed.scene, BINS, grid_mm=4.0)
    res = run_sorting(
        cell, perceiver, KinematicToolExecutor(raw.layout), BINS, feed=feed, config=LoopConfig(), safety=safety
    )
    f = assert_safe(res, safety, cell, "e-stop", parked=False)
    assert not f["resumed"] and "arm held where it stopped (e-stop engaged)" in f["steps"]
    assert res.stop_reason.startswith("fault (e-stop)")
    held_at = np.array(f["tool_mm"])
    assert np.allclose(raw.cup_face_mm(), held_at, atol=0.5)  # nothing moved after the stop
    # the operator clears the e-stop and runs the loop again on the same cell
    safety.clear_estop()
    res2 = run_sorting(
        cell, perceiver, KinematicToolExecutor(raw.layout), BINS, feed=feed, config=LoopConfig(), safety=safety
    )
    assert res2.accounted_for and res2.n_success >= 2 and res2.stop_reason == "nothing to pick: no pieces seen"


# -- the arm ------------------------------------------------------------------------------------------
def _arm_run(n=2, seed=11, inject=None, max_resumes=0):
    from spectralgrasp.cell.arm_executor import ArmExecutor
    from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
    from spectralgrasp.cell.oracle import OraclePerceiver
    from spectralgrasp.cell.sim_robot import arm_cell
    from spectralgrasp.world.scenes import make_scene

    raw = arm_cell(make_scene(seed=seed, layout="discrete", n_pieces=n, dyes=("black",)))
    raw.settle(0.2)
    cell = GuardedCell(raw)
    ex = ArmExecutor(cell)
    if inject is not None:
        inject(raw, ex)
    safety = Safety(cell, limits=SafetyLimits(max_resumes=max_resumes))
    feed = ScanFeed()
    res = run_sorting(
        cell,
        OraclePerceiver(lambda: feed.scene, BINS, grid_mm=4.0),
        ex,
        BINS,
        feed=feed,
        config=LoopConfig(max_cycles=3),
        safety=safety,
    )
    return res, cell, safety


def test_guarded_robot_refuses_setpoints_outside_the_workspace_and_under_estop():
    from spectralgrasp.cell.sim_robot import arm_cell
    from spectralgrasp.motion.kinematics import READY_Q_RAD, Workspace
    from spectralgrasp.world.scenes import make_scene

    raw = arm_cell(make_scene(seed=11, layout="discrete", n_pieces=1, dyes=("black",)))
    robot = GuardedRobot(raw.robot, Workspace(y_mm=(-400.0, -200.0)), raw.tool_length_mm)
    q0 = robot.get_observation().joint_positions_rad.copy()
    with pytest.raises(WorkspaceError, match="y = .* outside the workspace"):
        robot.send_action(RobotAction(READY_Q_RAD))  # the ready pose is in front of the base, y = 0
    robot.estop("test")
    with pytest.raises(EStopError, match="e-stop engaged"):
        robot.send_action(RobotAction(q0))
    assert np.allclose(robot.get_observation().joint_positions_rad, q0)  # nothing was sent
    robot.clear_estop()
    robot.send_action(RobotAction(q0))  # accepted again


@pytest.mark.slow
def test_ik_failure_after_the_arm_moved_ends_safe():
    def inject(raw, ex):
        solve = ex.ik.solve

        def failing(*a, **k):  # no joint solution once a piece is on the cup (the place motion)
            r = solve(*a, **k)
            return dataclasses.replace(r, ok=False, reason="J5 at its limit (injected)") if raw.held else r

        ex.ik.solve = failing

    res, cell, safety = _arm_run(inject=inject)
    f = assert_safe(res, safety, cell, "IK failure", n=2)
    assert "pick stopped after the arm moved" in f["error"]


@pytest.mark.slow
def test_an_arm_that_does_not_reach_its_goal_is_stopped_safe():
    import mujoco

    def inject(raw, ex):  # J1's drive loses power: its torque is clamped to ~0 (the gains stay)
        a = mujoco.mj_name2id(raw.model, mujoco.mjtObj.mjOBJ_ACTUATOR, "arm/J1")
        raw.model.actuator_forcelimited[a] = 1
        raw.model.actuator_forcerange[a] = (-1e-3, 1e-3)

    res, cell, safety = _arm_run(inject=inject)
    # caught as soon as the tool lags its set-point by 25 mm; the move to the safe pose then either
    # gets there without J1 or stops where the arm is (both safe: cup off, nothing commanded)
    f = assert_safe(res, safety, cell, "device error", n=2, parked=False)
    assert "does not reach its set-point" in f["error"] and f["during"] == "pick 0"
    assert any(s.startswith(("arm at the safe pose", "arm stopped where it is")) for s in f["steps"]), f["steps"]


@pytest.mark.slow
def test_arm_run_with_the_guards_sorts_normally():
    res, cell, safety = _arm_run(n=2)
    assert not safety.faults and res.n_success == 2 and res.accounted_for
