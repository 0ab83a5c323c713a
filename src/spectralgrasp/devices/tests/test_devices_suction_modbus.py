"""ModbusSuctionCup against pymodbus' own server in a separate process (RTU framing over TCP, loopback)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from contextlib import contextmanager

import pytest

from spectralgrasp.devices.protocols import SuctionCup
from spectralgrasp.devices.suction_modbus import ModbusSuctionCup, parse_modbus_url
from spectralgrasp.errors import DeviceError, DeviceTimeout, FieldError


@contextmanager
def relay(fault: str = "none", device_id: int = 1):
    """Start the fake relay board process; yield its rtu+tcp URL."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "spectralgrasp.devices.fake_modbus_relay",
            "--port",
            "0",
            "--fault",
            fault,
            "--device-id",
            str(device_id),
            "--lifetime-s",
            "60",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("listening on 127.0.0.1:"), line
        yield f"rtu+tcp://127.0.0.1:{int(line.split(':')[1].split()[0])}"
    finally:
        proc.kill()
        proc.wait(10)
        proc.stdout.close()


@pytest.fixture(scope="module")
def good_relay():
    with relay() as url:
        yield url


def test_switches_the_coil_and_reads_it_back(good_relay):
    cup = ModbusSuctionCup(good_relay, device_id=1, coil=0, timeout_s=0.5)
    assert isinstance(cup, SuctionCup)
    with cup, ModbusSuctionCup(good_relay, coil=0) as observer:
        cup.release()
        assert not cup.is_active() and not observer.is_active()
        cup.activate()
        assert cup.is_active()
        assert observer.is_active()  # the state lives on the board, not in the driver
        cup.release()
        assert not observer.is_active()
        with ModbusSuctionCup(good_relay, coil=1) as other:
            cup.activate()
            assert not other.is_active()  # coil 1 is a different relay
            cup.release()


def test_reports_the_board_identity(good_relay):
    with ModbusSuctionCup(good_relay) as cup:
        info = cup.identify()
    assert info == {"vendor": "SpectralGrasp", "product_code": "FAKE-RELAY-8", "revision": "1.0"}


def test_a_coil_the_board_does_not_have_is_an_exception_response(good_relay):
    with pytest.raises(DeviceError, match="coil 100.*exception 2 .ILLEGAL DATA ADDRESS.*check `coil`"):
        ModbusSuctionCup(good_relay, coil=100).connect()


def test_a_board_that_never_answers_times_out():
    with relay("silent") as url:
        cup = ModbusSuctionCup(url, timeout_s=0.2, retries=1)
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout, match="no answer to read coil within 0.2 s x 2 tries.*device_id"):
            cup.connect()
        assert 0.3 < time.monotonic() - t0 < 3.0


def test_a_wrong_device_id_times_out_like_on_a_bus(good_relay):
    with pytest.raises(DeviceTimeout, match="device id 7"):
        ModbusSuctionCup(good_relay, device_id=7, timeout_s=0.2, retries=0).connect()


def test_an_exception_response_names_the_exception():
    with relay("exception") as url:
        with pytest.raises(DeviceError, match="exception 4 .SERVER DEVICE FAILURE.*power-cycle"):
            ModbusSuctionCup(url).connect()


def test_a_dropped_connection_is_a_device_error():
    with relay("drop") as url:
        with pytest.raises(DeviceError, match="connection lost during read coil") as e:
            ModbusSuctionCup(url, timeout_s=0.5).connect()
        assert not isinstance(e.value, DeviceTimeout)


def test_a_relay_that_does_not_switch_is_caught_by_the_read_back():
    with relay("stuck") as url, ModbusSuctionCup(url) as cup:
        with pytest.raises(DeviceError, match="reads back OFF after writing ON"):
            cup.activate()


def test_nobody_listening_and_not_connected():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again below: nothing listens there
    with pytest.raises(DeviceError, match="cannot open the link.*fake_modbus_relay"):
        ModbusSuctionCup(f"rtu+tcp://127.0.0.1:{port}", timeout_s=0.2).connect()
    with pytest.raises(DeviceError, match="not connected"):
        ModbusSuctionCup(f"rtu+tcp://127.0.0.1:{port}").activate()
    with pytest.raises(DeviceError, match="/dev/ttyNOPE.*dialout"):
        ModbusSuctionCup("serial:///dev/ttyNOPE", timeout_s=0.2).connect()


def test_urls():
    ln = parse_modbus_url("serial:///dev/ttyUSB0?baudrate=38400&parity=E")
    assert (ln.transport, ln.address, ln.baudrate, ln.parity, ln.stopbits, ln.bytesize) == (
        "serial",
        "/dev/ttyUSB0",
        38400,
        "E",
        1,
        8,
    )
    assert parse_modbus_url("serial:///dev/ttyUSB1").baudrate == 38400  # the release's default
    assert parse_modbus_url("serial:///dev/ttyS0?parity=n&stopbits=2").parity == "N"
    ln = parse_modbus_url("rtu+tcp://10.0.0.5:4001")
    assert (ln.transport, ln.address, ln.tcp_port) == ("rtu+tcp", "10.0.0.5", 4001)
    assert parse_modbus_url("tcp://relay.local").tcp_port == 502
    for bad, what in [
        ("http://x:1", "scheme"),
        ("serial://dev/ttyUSB0", "three slashes"),
        ("serial:///dev/ttyUSB0?baud=9600", "unknown serial option"),
        ("serial:///dev/ttyUSB0?parity=X", "parity"),
        ("serial:///dev/x?baudrate=fast", "baudrate"),
        ("rtu+tcp://:502", "no host"),
        ("rtu+tcp://h:99999", "valid URL"),
        ("tcp://h:1/x", "no path"),
    ]:
        with pytest.raises(FieldError, match=what):
            parse_modbus_url(bad)
    for kw, field in [
        ({"device_id": 300}, "device_id"),
        ({"coil": -1}, "coil"),
        ({"timeout_s": 0}, "timeout_s"),
        ({"retries": -1}, "retries"),
    ]:
        with pytest.raises(FieldError, match=field):
            ModbusSuctionCup("tcp://h:1", **kw)


def test_cli_switches_the_relay_and_reports_failures(good_relay):
    from typer.testing import CliRunner

    from spectralgrasp.cli.main import app

    runner = CliRunner()
    res = runner.invoke(app, ["hw", "suction", "on", "--modbus", good_relay, "--device-id", "1", "--coil", "2"])
    assert res.exit_code == 0, res.output
    assert "coil 2): coil is ON (read back)" in res.output
    with ModbusSuctionCup(good_relay, coil=2) as cup:
        assert cup.is_active()
    res = runner.invoke(app, ["hw", "suction", "off", "--modbus", good_relay, "--coil", "2"])
    assert res.exit_code == 0 and "coil is OFF" in res.output
    res = runner.invoke(app, ["hw", "suction", "on", "--modbus", good_relay, "--device-id", "9", "--timeout-s", "0.1"])
    text = " ".join(res.output.split())  # rich wraps long lines
    assert res.exit_code == 2 and "no answer to read coil" in text and "Traceback" not in text
    res = runner.invoke(app, ["hw", "suction", "on", "--modbus", "http://x"])
    assert res.exit_code == 2 and "scheme" in res.output
    res = runner.invoke(app, ["hw", "suction", "maybe", "--modbus", good_relay])
    assert res.exit_code != 0 and "on or off" in res.output


@contextmanager
def null_modem():
    """Two pseudo-terminals joined like a null-modem cable: yields (tty_a, tty_b)."""
    import select
    import threading
    import tty

    (ma, sa), (mb, sb) = os.openpty(), os.openpty()
    for fd in (sa, sb):
        tty.setraw(fd)
    stop = threading.Event()

    def pump():
        while not stop.is_set():
            ready, _, _ = select.select([ma, mb], [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue
                os.write(mb if fd == ma else ma, data)

    th = threading.Thread(target=pump, daemon=True)
    th.start()
    try:
        yield os.ttyname(sa), os.ttyname(sb)
    finally:
        stop.set()
        th.join(2)
        for fd in (ma, sa, mb, sb):
            os.close(fd)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pseudo-terminal null modem needs Linux")
def test_serial_rtu_over_a_null_modem():
    # RTU on a tty end to end (framing, CRC, inter-frame timing); 8N1 because pseudo-terminals refuse parity.
    with null_modem() as (tty_client, tty_board):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "spectralgrasp.devices.fake_modbus_relay",
                "--serial",
                tty_board,
                "--parity",
                "N",
                "--lifetime-s",
                "60",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        try:
            assert proc.stdout.readline().startswith(f"listening on {tty_board}")
            with ModbusSuctionCup(f"serial://{tty_client}?baudrate=38400&parity=N", timeout_s=0.5) as cup:
                cup.activate()
                assert cup.is_active()
                cup.release()
                assert not cup.is_active()
        finally:
            proc.kill()
            proc.wait(10)
            proc.stdout.close()


def test_part_present_switch_on_a_discrete_input_and_an_in_process_relay_with_live_state():
    from spectralgrasp.devices.fake_modbus_relay import FakeRelay, RelayState

    present, switched = [False], []
    state = RelayState(on_coil=lambda a, v: switched.append((a, v)), read_inputs=lambda: [present[0]])
    with FakeRelay(state) as board:
        with pytest.raises(FieldError, match="part_present_input"):
            ModbusSuctionCup(board.url, part_present_input=-1)
        with ModbusSuctionCup(board.url) as plain:
            assert not plain.has_part_present
            with pytest.raises(DeviceError, match="no part-present switch configured.*suction.part_present_input"):
                plain.part_present()
        with ModbusSuctionCup(board.url, part_present_input=0, timeout_s=0.3, retries=0) as cup:
            assert cup.has_part_present and not cup.part_present()
            present[0] = True
            assert cup.part_present()  # read from the board each time, never cached
            cup.activate()
            assert switched == [(0, True)] and cup.is_active()
            state.exception_on_write = state.writes + 1  # the next write fails once, then the board recovers
            with pytest.raises(DeviceError, match="write coil OFF refused: Modbus exception 4"):
                cup.release()
            assert cup.is_active() and switched == [(0, True)]  # refused: the coil kept its state
            cup.release()
            assert not cup.is_active() and switched[-1] == (0, False)
