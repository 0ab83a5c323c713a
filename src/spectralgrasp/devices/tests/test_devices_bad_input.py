"""Bad input to the device layer: configuration files, Modbus URLs, SGSERVO/1 (both directions), SGARM/1.

Property: whatever arrives, the code returns a valid result or raises the project's typed errors
(FieldError for configuration, DeviceError for a device); never another exception, never a hang.
"""

from __future__ import annotations

import math
import socket
import tempfile
import threading
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spectralgrasp.devices.config import PRISM, PRISM_KEYS, SCHEMA, SECTIONS, load_config, parse_config
from spectralgrasp.devices.fake_servo_server import FakeServoServer
from spectralgrasp.devices.servo_tcp import TcpScanServo
from spectralgrasp.devices.suction_modbus import parse_modbus_url
from spectralgrasp.errors import DeviceError, FieldError

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
EXAMPLE = Path(__file__).resolve().parents[4] / "docs" / "hardware.example.toml"

# --- configuration -------------------------------------------------------------------------------

TOML_SCALAR = (
    st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats() | st.text(max_size=12) | st.dates() | st.datetimes()
)
TOML_VALUE = st.recursive(
    TOML_SCALAR,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=8,
)
KEYS = sorted({"kind", *(k for keys in SCHEMA.values() for k in keys), *PRISM_KEYS})
KINDS = sorted({k for _, k in SCHEMA})


def _check(doc) -> None:
    try:
        cfg = parse_config(doc, "fuzz.toml")
    except FieldError as e:
        assert e.field and e.fix  # every refusal names a key and says what to do
        return
    for d in cfg.devices():
        assert (d.section, d.kind) in SCHEMA


@FUZZ
@given(
    st.dictionaries(
        st.sampled_from(SECTIONS + (PRISM,)) | st.text(max_size=8),
        st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=8), st.sampled_from(KINDS) | TOML_VALUE, max_size=6)
        | TOML_VALUE,
        max_size=4,
    )
)
def test_any_toml_document_is_a_configuration_or_a_field_error(doc):
    _check(doc)


@FUZZ
@given(st.sampled_from(sorted(SCHEMA)), st.sampled_from(KEYS), TOML_VALUE)
def test_any_value_for_any_key_of_a_real_configuration(section_kind, key, value):
    doc = tomllib.loads(EXAMPLE.read_text())
    section, kind = section_kind
    doc[section] = {**doc.get(section, {}), "kind": kind, key: value}
    _check(doc)


@FUZZ
@given(st.sampled_from(sorted(PRISM_KEYS)), TOML_VALUE | st.floats())
def test_any_prism_value_is_a_geometry_or_a_field_error(key, value):
    from spectralgrasp.devices.check import prism_geometry

    try:
        cfg = parse_config({PRISM: {key: value}}, "fuzz.toml")
        prism_geometry(cfg, width_px=64)
    except FieldError as e:
        assert e.fix


@FUZZ
@given(st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_a_configuration_file_of_any_bytes_loads_or_is_a_field_error(data):
    with tempfile.NamedTemporaryFile(suffix=".toml", delete=False) as f:
        f.write(data)
    try:
        load_config(f.name)
    except FieldError:
        pass
    finally:
        Path(f.name).unlink()


@FUZZ
@given(st.text(max_size=60) | st.from_regex(r"(serial|rtu\+tcp|tcp)://[^\s]{0,30}", fullmatch=True))
def test_any_modbus_url_parses_or_is_a_field_error(url):
    try:
        link = parse_modbus_url(url)
    except FieldError:
        return
    assert link.transport in ("serial", "rtu+tcp", "tcp") and link.address


# --- SGSERVO/1, what the driver reads -----------------------------------------------------------

_NUM = st.one_of(
    st.floats().map(repr), st.integers().map(str), st.sampled_from(["nan", "inf", "-inf", "1e999", "", "x"])
)
_LINE = st.one_of(
    st.binary(max_size=60),
    st.tuples(
        st.sampled_from(["OK PONG", "OK STREAM ON", "OK STATUS", "OK TIME", "OK MOVE", "ENC", "ERR", "OK"]),
        st.lists(_NUM, max_size=4),
    ).map(lambda t: " ".join([t[0], *t[1]]).encode()),
)
_REPLY = st.lists(_LINE, max_size=3).map(lambda lines: b"".join(ln + b"\n" for ln in lines))
_GOOD = {
    b"PING": b"OK PONG SGSERVO/1\n",
    b"STREAM": b"OK STREAM ON 1000\n",
    b"STATUS": b"OK STATUS 0 1.0 0.5\n",
    b"TIME": b"OK TIME 1.0\n",
}


class _ScriptedController:
    """A TCP peer answering the k-th command with script[k] (the rest: a correct answer, or silence)."""

    def __init__(self, script: list[bytes], good: dict[bytes, bytes] = _GOOD):
        self.script, self.good = script, good
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        try:
            conn, _ = self.listener.accept()
        except OSError:
            return
        with conn:
            buf, k = b"", 0
            conn.settimeout(2.0)
            while True:
                try:
                    chunk = conn.recv(4096)
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    reply = self.script[k] if k < len(self.script) else self.good.get(line.split(b" ")[0], b"")
                    k += 1
                    try:
                        conn.sendall(reply)
                    except OSError:
                        return

    def close(self):
        self.listener.close()
        self.thread.join(3)


@FUZZ
@given(st.lists(_REPLY, min_size=1, max_size=5))
def test_any_controller_reply_is_a_result_or_a_device_error(script):
    peer = _ScriptedController(script)
    servo = TcpScanServo("127.0.0.1", peer.listener.getsockname()[1], timeout_s=0.05)
    try:
        servo.connect()
        s = servo.read_angle()
        assert math.isfinite(s.angle_rad) and math.isfinite(s.timestamp_s)
        assert servo.is_moving() in (True, False)
        assert all(math.isfinite(e.angle_rad) for e in servo.encoder_samples())
        assert math.isfinite(servo.controller_time_s())
    except DeviceError:
        pass
    finally:
        servo.disconnect()
        peer.close()


_ARM_STATE = b"STATE 1.0 " + b"0.1 " * 12 + b"100 200 300 0\n"
_ARM_GOOD = {
    b"PING": b"OK PONG SGARM/1 6\n",
    b"INFO": b"OK INFO X 1\n",
    b"LIMITS": b"OK LIMITS " + b"-3 " * 6 + b"3 " * 6 + b"1 " * 5 + b"1\n",
    b"STREAM": b"OK STREAM ON 100\n" + _ARM_STATE,
    b"FAULT": b"OK FAULT 0\n" + _ARM_STATE,
}
_ARM_LINE = st.one_of(
    st.binary(max_size=60),
    st.tuples(
        st.sampled_from(["OK PONG SGARM/1", "OK INFO", "OK LIMITS", "OK STREAM ON", "OK FAULT", "STATE", "ERR"]),
        st.lists(_NUM, max_size=18),
    ).map(lambda t: " ".join([t[0], *t[1]]).encode()),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])  # each can wait 0.05 s
@given(
    st.lists(st.lists(_ARM_LINE, max_size=3).map(lambda ls: b"".join(ln + b"\n" for ln in ls)), min_size=1, max_size=5)
)
def test_any_arm_controller_reply_is_a_result_or_a_device_error(script):
    from spectralgrasp.devices.robot_tcp import TcpRobot

    peer = _ScriptedController(script, _ARM_GOOD)
    robot = TcpRobot("127.0.0.1", peer.listener.getsockname()[1], timeout_s=0.05, state_timeout_s=0.05)
    try:
        robot.connect()
        obs = robot.get_observation()
        assert obs.joint_positions_rad.shape == (6,) and np.all(np.isfinite(obs.tool_xyz_mm))
        assert isinstance(robot.fault_reason(), str)
    except DeviceError:
        pass
    finally:
        robot.disconnect()
        peer.close()


# --- SGSERVO/1, what the controller reads --------------------------------------------------------


class _Conn:
    streaming = False


@pytest.fixture(scope="module")
def controller():
    with FakeServoServer(lifetime_s=120.0) as srv:
        yield srv


@settings(max_examples=150, deadline=None)
@given(
    st.binary(max_size=80)
    | st.tuples(
        st.sampled_from(["PING", "MOVE", "SWEEP", "STREAM", "STATUS", "TIME", "STOP", "move"]),
        st.lists(_NUM, max_size=3),
    ).map(lambda t: " ".join([t[0], *t[1]]).encode())
)
def test_the_fake_controller_answers_any_line_with_one_protocol_reply(controller, raw):
    reply = controller.handle(raw, _Conn())
    assert "\n" not in reply and reply.isascii()
    assert reply.startswith("OK ") or (reply.startswith("ERR ") and reply.split()[1].isdigit())
