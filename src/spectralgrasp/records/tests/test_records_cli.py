"""The CLI of the records and the soak: replay writes the report; the soak's criteria are checked."""

import json

import pytest
from typer.testing import CliRunner

from spectralgrasp.cli.main import app
from spectralgrasp.records.tests._cellrun import tiny_run


@pytest.mark.slow
def test_replay_command_writes_the_report_and_refuses_a_bad_file(tmp_path):
    rec = tmp_path / "run.mcap"
    tiny_run(2, record_path=rec)
    r = CliRunner().invoke(app, ["replay", str(rec), "-o", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "rep" / "run.json").read_text())["picks"] == 2
    (tmp_path / "bad.mcap").write_bytes(b"not mcap at all")
    r = CliRunner().invoke(app, ["replay", str(tmp_path / "bad.mcap"), "-o", str(tmp_path / "rep2")])
    assert r.exit_code == 2 and "bad.mcap" in r.output


def test_soak_counts_faults_and_accounts_for_every_piece():
    from spectralgrasp.experiments.soak import SoakSetup, run

    r = run(SoakSetup(picks=4, batch_size=2, warmup_batches=1, fault_every=3))
    assert (
        r["picks"] >= 4 and not r["crashes"] and not r["batches_not_accounted_for"] and not r["records_not_read_back"]
    )
    assert r["faults_injected"] >= 1 and r["faults_resumed"] == r["faults_injected"] == r["faults_handled"]
    assert r["pieces"] == 2 * r["batches"] and r["rss_growth_pct"] is not None


@pytest.mark.slow
def test_soak_quick_command(tmp_path):
    r = CliRunner().invoke(app, ["experiment", "soak", "--quick", "--json", str(tmp_path / "soak.json")])
    out = json.loads((tmp_path / "soak.json").read_text())
    assert out["picks"] >= 30 and not out["crashes"] and out["faults_injected"] >= 1
    assert r.exit_code == (0 if out["passed"] else 1)


def test_native_heap_tells_in_use_from_free_held_and_trim_gives_pages_back():
    import ctypes

    from spectralgrasp.experiments.soak import _libc, native_heap, rss_bytes, trim_heap

    libc = _libc()
    if libc is None:
        pytest.skip("not glibc: mallinfo2/malloc_trim unavailable (the soak then reports None)")
    libc.malloc.restype = ctypes.c_void_p
    libc.free.argtypes = [ctypes.c_void_p]
    h0 = native_heap()
    blocks = [libc.malloc(4096) for _ in range(20_000)]  # 80 MiB of small blocks (below mmap's threshold)
    for b in blocks:
        ctypes.memset(b, 1, 4096)  # touch them: resident
    pin = libc.malloc(64)  # above them: the heap's top cannot shrink by itself (as in a fragmented heap)
    h1 = native_heap()
    assert h1["in_use"] - h0["in_use"] > 70 * 2**20
    for b in blocks:
        libc.free(b)
    h2 = native_heap()  # (compared with h1: earlier tests may have left free chunks these reused)
    assert h1["in_use"] - h2["in_use"] > 70 * 2**20  # freed: no longer in use ...
    assert h2["free_held"] - h1["free_held"] > 70 * 2**20  # ... but still held by the allocator
    before = rss_bytes()
    assert trim_heap()
    assert before - rss_bytes() > 50 * 2**20  # the pages went back to the OS
    libc.free(pin)
