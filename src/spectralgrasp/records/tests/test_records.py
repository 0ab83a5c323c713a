"""Run records: what a run writes reads back; a file cut short keeps its whole picks; kill -9 mid-pick."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from spectralgrasp.cell.replay import replay
from spectralgrasp.errors import RecordFormatError
from spectralgrasp.records.reader import read_record
from spectralgrasp.records.tests._cellrun import GridScanner, tiny_run


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    res, cell, safety = tiny_run(3, record_path=path, scanner=GridScanner())
    return path, res


def test_record_reads_back_every_pick_scan_and_outcome(finished):
    path, res = finished
    log = read_record(path)
    assert log.complete and not log.cut_short
    assert [(p["cycle"], p["target_sample"], p["verified"]) for p in log.picks] == [
        (r.cycle, r.target_sample, r.verified) for r in res.picks
    ]
    assert len(log.scans) == res.scans and len(log.images) == res.scans  # a pseudo-RGB per scan
    assert log.end["n_success"] == res.n_success and log.end["accounted_for"]
    assert {p["sample_id"] for p in log.end["pieces"]} == {p.sample_id for p in res.pieces}
    assert all(len(p["path_mm"]) > 10 for p in log.picks)  # the trajectory is there


def test_foxglove_channels_have_json_schemas(finished):
    from mcap.reader import make_reader

    with open(finished[0], "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    assert topics["/scan/image"].name == "foxglove.CompressedImage"
    assert all(c.message_encoding == "json" for c in summary.channels.values())
    assert all(s.encoding == "jsonschema" and json.loads(s.data)["type"] == "object" for s in topics.values())


def test_a_file_cut_anywhere_keeps_every_whole_pick(finished, tmp_path):
    data = Path(finished[0]).read_bytes()
    full = read_record(finished[0])
    n_prev = None
    refused = 0
    for cut in range(len(data) - 1, 0, -max(1, len(data) // 60)):
        p = tmp_path / "cut.mcap"
        p.write_bytes(data[:cut])
        try:
            log = read_record(p)
        except RecordFormatError:  # cut inside the header / schemas / run meta (written and fsynced first)
            assert n_prev == 0
            refused += 1
            continue
        assert not refused  # once refused, every shorter cut is refused too
        assert not log.complete and log.cut_short

        def strip(picks):  # 'verified' is appended by the next scan: it may be cut off on its own
            return [{k: v for k, v in p.items() if k != "verified"} for p in picks]

        assert strip(log.picks) == strip(full.picks[: len(log.picks)])  # a prefix, never a torn pick
        assert n_prev is None or len(log.picks) <= n_prev
        n_prev = len(log.picks)
    assert n_prev == 0 and refused > 0


def test_nan_fields_are_written_as_null(tmp_path):
    from types import SimpleNamespace

    import numpy as np

    from spectralgrasp.records.writer import RunRecorder

    with RunRecorder(tmp_path / "n.mcap") as rec:
        rec.on_pick(
            SimpleNamespace(
                cycle=0,
                object_id=1,
                label="silk/black",
                bin_name="silk",
                suction_xy_mm=(1.0, 2.0),
                target_sample="s",
                carried=(),
                ok=False,
                reason="",
                verified="",
                start_s=0.0,
                duration_s=0.5,
                tracking_error_mm=float("nan"),
                path_mm=np.full((3, 3), np.inf),
            )
        )
    pick = read_record(tmp_path / "n.mcap").picks[0]
    assert pick["tracking_error_mm"] is None and pick["path_mm"][0] == [None, None, None]


def test_not_a_record_is_refused_with_the_file_named(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(os.urandom(300))
    with pytest.raises(RecordFormatError, match="x.mcap"):
        read_record(p)
    with pytest.raises(RecordFormatError, match="does not exist"):
        read_record(tmp_path / "missing.mcap")


def test_replay_rebuilds_the_report(finished, tmp_path):
    s = replay(finished[0], tmp_path / "report")
    assert (tmp_path / "report" / "index.html").is_file() and (tmp_path / "report" / "pseudo_rgb.png").is_file()
    page = (tmp_path / "report" / "index.html").read_text()
    assert f"{finished[1].n_success} of 3 pieces in their material" in page
    assert s["accounted_for"] and s["picks"] == len(finished[1].picks)


@pytest.mark.slow
def test_kill_9_mid_pick_loses_at_most_that_pick(tmp_path):
    path = tmp_path / "crash.mcap"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    child = subprocess.Popen(
        [sys.executable, "-m", "spectralgrasp.records.tests._crash_child", str(path), "3"],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    logged = []
    t0 = time.time()
    try:
        for line in child.stdout:
            if line.startswith("PICK"):
                logged.append(line.split()[1:])
            if line.startswith("MID_PICK"):
                break
            assert time.time() - t0 < 240, "the child did not reach the middle of pick 3"
        os.kill(child.pid, signal.SIGKILL)  # in the middle of the fourth pick
    finally:
        child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL and len(logged) == 3
    log = read_record(path)
    assert not log.complete and log.end is None
    assert [[str(p["cycle"]), p["target_sample"]] for p in log.picks] == logged
    s = replay(path, tmp_path / "report")
    assert s["picks"] == 3 and not s["accounted_for"] and s["stop_reason"].startswith("record cut short")
    assert all(p["where"] == "unknown" for p in s["pieces"])


def test_a_flipped_byte_is_reported_as_damage_and_the_intact_picks_after_it_are_kept(finished, tmp_path):
    data = bytearray(Path(finished[0]).read_bytes())
    full = read_record(finished[0])
    i = data.find(b'"bin_name": "')  # inside the first pick's message
    assert i > 0
    data[i + 13] ^= 0x01  # 'l'inen -> 'm'inen, say: a payload byte, the framing intact
    p = tmp_path / "flipped.mcap"
    p.write_bytes(bytes(data))
    log = read_record(p)
    assert log.complete and not log.cut_short  # the footer is there: not a crash
    assert len(log.damaged) == 1 and log.damaged[0]["topic"] in ("/pick", "/decision")
    lo, hi = log.damaged[0]["bytes"]
    assert lo <= i < hi  # the range names where the damage is
    kept = {(m["cycle"], m["start_s"]) for m in log.picks}
    assert len(kept) >= len(full.picks) - 1  # only the damaged message is lost; the later picks are read
    assert full.picks[-1]["cycle"] in {c for c, _ in kept}
    out = replay(p, tmp_path / "report")
    assert out["damaged"] and "DAMAGED" in (tmp_path / "report" / "index.html").read_text()


def test_a_broken_record_in_a_finished_file_is_damage_not_a_crash(finished, tmp_path):
    data = bytearray(Path(finished[0]).read_bytes())
    i = data.find(b'"cycle": 1')
    # bytes just before a message's payload (its record header: lengths, channel, times) made absurd
    data[i - 40 : i - 32] = b"\xff" * 8
    p = tmp_path / "broken.mcap"
    p.write_bytes(bytes(data))
    log = read_record(p)
    assert not log.cut_short and len(log.damaged) >= 1  # reported as damage where it is, not as a crash
