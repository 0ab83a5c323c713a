"""Soak: many picks in a row through the loop, the guards and the recorder; nothing may leak or crash.

`spectralgrasp experiment soak --picks 1000 --json out.json [--quick] [--fault-every 50] [--max-wall-s S]`

What runs: batches of `batch_size` pieces (a new discrete scene each, seeds in turn) sorted by
cell.loop.run_sorting until `picks` picks have been made, with the cheapest cell settings -- the
KINEMATIC cup (no arm: cell.pick.KinematicToolExecutor), the ORACLE perceiver (ground truth, no
scanner: each scan counts its 2.4 s of simulated sweep) -- and everything that must hold on a
long run switched on: the device guards and the safe-state procedure (cell.safety), one run record
per batch (records.writer, fsynced per pick), read back after the batch (every pick recovered).
Every `fault_every`-th cup-on switch raises a Modbus timeout (a transient fault: safe state, resume).

Pass criteria (reported, not assumed): zero crashes (an exception out of a batch), every piece of
every batch accounted for, every batch's record read back with all its picks, memory growth under
5 %: resident set size (RSS, /proc) after the warm-up batches vs at the end, after a gc. With
`trace_python` the Python heap is traced too (tracemalloc, from the warm-up on): it slows the run
several times and its own tables count in the RSS, so it is a separate run, not the RSS figure.

Native memory: after each batch the C heap is read from glibc (`mallinfo2`: bytes in use vs bytes
free but still held), so a growing RSS can be told apart as a leak (in-use bytes grow) or as the
allocator keeping freed pages (free bytes grow: fragmentation of its arenas by the many short-lived
numpy and MuJoCo buffers of a batch). With `trim_heap` (the default) the process then hands the
free pages back to the OS (`malloc_trim(0)`), as a long-running cell process should; the RSS
figure is taken after that, and the untrimmed RSS is reported beside it. Elsewhere than glibc the
heap columns are None and nothing is trimmed.
"""

from __future__ import annotations

import ctypes
import functools
import gc
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from spectralgrasp.errors import DeviceTimeout, FieldError
from spectralgrasp.experiments.result import ExperimentResult


@dataclass(frozen=True)
class SoakSetup:
    picks: int = 1000
    batch_size: int = 13
    seed: int = 0
    fault_every: int = 50  # cup-on switches between injected Modbus timeouts; 0: none
    # RSS rises over the first ~5 batches (65 picks) as MuJoCo, numpy and the allocator reach their
    # working set, then stays flat (the 1000-pick run's per-batch curve, docs/records.md)
    warmup_batches: int = 5
    record: bool = True
    trace_python: bool = False  # tracemalloc's own tables inflate the RSS: a separate run
    quick: bool = False  # 30 picks, 6 per batch, 1 warm-up batch: a check, not the soak
    max_wall_s: float | None = None  # stop after the batch that passes this wall time (reported)
    grid_mm: float = 4.0  # the oracle's grid (the cheapest that still finds a 30 mm cup's footprint)
    trim_heap: bool = True  # malloc_trim(0) after each batch (module docstring); False: measure without it

    def __post_init__(self) -> None:
        if self.picks < 1 or self.batch_size < 1 or self.fault_every < 0:
            raise FieldError(
                "experiment soak", "picks/batch_size/fault_every", "picks and batch_size >= 1, fault_every >= 0"
            )


class _FlakyValve:
    """The simulated valve with a Modbus timeout on every n-th switch (a relay that misses a reply).
    In-process (cell.safety.in_process): called without the timeout thread, like the sim valve."""

    in_process = True

    def __init__(self, raw, every: int, counter: dict):
        from spectralgrasp.cell.sim_cell import SimSuctionCup

        self.inner = SimSuctionCup(raw)
        self.inner.connect()
        self.every, self.counter = every, counter

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def _switch(self, on: bool) -> None:
        self.counter["switches"] += 1
        self.counter["on"] += on
        if self.every and on and self.counter["on"] % self.every == 0:
            self.counter["injected"] += 1
            raise DeviceTimeout("modbus relay (soak)", "no reply to write coil 0 (injected)")
        (self.inner.activate if on else self.inner.release)()

    def activate(self) -> None:
        self._switch(True)

    def release(self) -> None:
        self._switch(False)

    def is_active(self) -> bool:
        return self.inner.is_active()

    def part_present(self) -> bool:
        return self.inner.part_present()


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class _MallInfo2(ctypes.Structure):  # glibc's struct mallinfo2 (malloc.h)
    _fields_ = [
        (n, ctypes.c_size_t)
        for n in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


@functools.cache
def _libc():
    """The C library with mallinfo2 (glibc >= 2.33) and malloc_trim, loaded once; None elsewhere."""
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.mallinfo2.restype = _MallInfo2
        _ = libc.malloc_trim  # AttributeError where the C library has none
    except (OSError, AttributeError):
        return None
    return libc


def native_heap() -> dict[str, int] | None:
    """The C heap per glibc's mallinfo2: bytes in use (arenas + mmapped blocks) and bytes free but
    still held by the allocator; None where that is not glibc."""
    libc = _libc()
    if libc is None:
        return None
    m = libc.mallinfo2()
    return {"in_use": int(m.uordblks + m.hblkhd), "free_held": int(m.fordblks)}


def trim_heap() -> bool:
    """Give the C heap's free pages back to the OS (glibc malloc_trim(0)); False where unsupported."""
    libc = _libc()
    if libc is None:
        return False
    libc.malloc_trim(0)
    return True


def run(
    setup: SoakSetup, progress: Callable[[str], None] | None = None, record_dir: str | Path | None = None
) -> ExperimentResult:
    import tracemalloc

    from spectralgrasp.cell.layout import CellLayout, fibre_bins
    from spectralgrasp.cell.loop import LoopConfig, ScanFeed, run_sorting
    from spectralgrasp.cell.oracle import OraclePerceiver
    from spectralgrasp.cell.pick import KinematicToolExecutor
    from spectralgrasp.cell.safety import GuardedCell, Safety
    from spectralgrasp.cell.sim_cell import SimCell
    from spectralgrasp.records.reader import read_record
    from spectralgrasp.records.writer import RunRecorder
    from spectralgrasp.world.scenes import make_scene

    if setup.quick:
        setup = SoakSetup(
            **{
                **asdict(setup),
                "picks": min(setup.picks, 30),
                "batch_size": min(setup.batch_size, 6),
                "warmup_batches": 1,
                "fault_every": min(setup.fault_every or 10, 10),
            }
        )
    bins = fibre_bins(CellLayout())
    t0 = time.perf_counter()
    tmp = tempfile.TemporaryDirectory(prefix="soak-") if record_dir is None else None
    rdir = Path(record_dir or tmp.name)
    rdir.mkdir(parents=True, exist_ok=True)
    counter = {"switches": 0, "on": 0, "injected": 0}
    picks = pieces = successes = batches = 0
    crashes: list[str] = []
    unaccounted: list[int] = []
    records_bad: list[str] = []
    faults = resumed = 0
    stops: dict[str, int] = {}
    rss: list[tuple[int, int]] = []  # (picks so far, RSS bytes) after each batch (after the trim, if on)
    rss_untrimmed: list[int] = []  # RSS bytes after each batch, before any trim
    heap: list[dict[str, int] | None] = []  # the C heap after each batch, before any trim
    rss_warm = heap_warm = None
    sim_s = 0.0
    stopped_early = ""
    while picks < setup.picks:
        k = batches
        batches += 1
        try:
            raw = SimCell(
                make_scene(seed=setup.seed * 100_000 + k, layout="discrete", n_pieces=setup.batch_size, dyes=("black",))
            )
            raw.settle(0.2)
            cell = GuardedCell(raw, suction=_FlakyValve(raw, setup.fault_every, counter))
            feed = ScanFeed()
            safety = Safety(cell)
            path = rdir / f"batch_{k:04d}.mcap"
            rec = RunRecorder(path, {"soak": asdict(setup), "batch": k}, raw, bins) if setup.record else None
            res = run_sorting(
                cell,
                OraclePerceiver(lambda: feed.scene, bins, cell.cup_params.radius_mm, grid_mm=setup.grid_mm),
                KinematicToolExecutor(raw.layout),
                bins,
                feed=feed,
                config=LoopConfig(),
                recorder=rec,
                safety=safety,
            )
            if rec is not None:
                rec.close()
                log = read_record(path)
                if not (log.complete and len(log.picks) == len(res.picks) and log.end is not None):
                    records_bad.append(f"batch {k}: {len(log.picks)} of {len(res.picks)} picks read back")
                path.unlink()
            raw.close()
        except Exception as e:  # noqa: BLE001 -- a crash is what the soak counts
            crashes.append(f"batch {k}: {type(e).__name__}: {e}")
            continue
        picks += len(res.picks)
        pieces += len(res.pieces)
        successes += res.n_success
        sim_s += res.sim_time_s
        faults += len(safety.faults)
        resumed += sum(f["resumed"] for f in safety.faults)
        stops[res.stop_reason] = stops.get(res.stop_reason, 0) + 1
        if not (res.accounted_for and len(res.pieces) == setup.batch_size):
            unaccounted.append(k)
        del res, cell, raw, feed, safety, rec
        gc.collect()
        rss_untrimmed.append(rss_bytes())
        heap.append(native_heap())
        if setup.trim_heap:
            trim_heap()
        rss.append((picks, rss_bytes()))
        if batches == setup.warmup_batches:
            rss_warm = rss[-1][1]
            if setup.trace_python:
                tracemalloc.start()
                heap_warm = tracemalloc.get_traced_memory()[0]
        if progress:
            progress(f"batch {batches}: {picks} picks, RSS {rss[-1][1] / 2**20:.1f} MiB, {len(crashes)} crashes")
        if len(crashes) > 10:
            break
        if setup.max_wall_s is not None and time.perf_counter() - t0 > setup.max_wall_s:
            stopped_early = f"wall-time budget {setup.max_wall_s:g} s reached after {picks} of {setup.picks} picks"
            break
    heap_end = tracemalloc.get_traced_memory()[0] if tracemalloc.is_tracing() else None
    if tracemalloc.is_tracing():
        tracemalloc.stop()
    if tmp is not None:
        tmp.cleanup()
    rss_end = rss[-1][1] if rss else None
    if rss_warm is None and rss:
        rss_warm = rss[0][1]
    growth = 100.0 * (rss_end - rss_warm) / rss_warm if rss_warm and rss_end else None
    half = rss[len(rss) // 2][1] if rss else None  # a leak shows as growth over the second half too
    growth_half = 100.0 * (rss_end - half) / half if half and rss_end else None
    warm_i = min(setup.warmup_batches, len(rss)) - 1 if rss else None

    def growth_of(series: list[int]) -> float | None:
        if warm_i is None or warm_i < 0 or not series[warm_i]:
            return None
        return round(100.0 * (series[-1] - series[warm_i]) / series[warm_i], 3)

    heap_ok = bool(heap) and all(h is not None for h in heap)
    ok = (
        not stopped_early
        and not crashes
        and not unaccounted
        and not records_bad
        and growth is not None
        and growth < 5.0
    )
    figures = {
        "picks": picks,
        "picks_asked": setup.picks,
        "stopped_early": stopped_early,
        "batches": batches,
        "pieces": pieces,
        "in_their_bins": successes,
        "success_rate": successes / pieces if pieces else 0.0,
        "crashes": crashes,
        "batches_not_accounted_for": unaccounted,
        "records_not_read_back": records_bad,
        "faults_injected": counter["injected"],
        "faults_handled": faults,
        "faults_resumed": resumed,
        "stop_reasons": stops,
        "rss_mib_after_warmup": round(rss_warm / 2**20, 2) if rss_warm else None,
        "rss_mib_end": round(rss_end / 2**20, 2) if rss_end else None,
        "rss_growth_pct": round(growth, 3) if growth is not None else None,
        "rss_growth_pct_second_half": round(growth_half, 3) if growth_half is not None else None,
        "rss_untrimmed_growth_pct": growth_of(rss_untrimmed),
        "native_heap_in_use_growth_pct": growth_of([h["in_use"] for h in heap]) if heap_ok else None,
        "native_heap_mib_after_warmup": (
            {k: round(v / 2**20, 2) for k, v in heap[warm_i].items()}
            if heap_ok and warm_i is not None and warm_i >= 0
            else None
        ),
        "native_heap_mib_end": {k: round(v / 2**20, 2) for k, v in heap[-1].items()} if heap_ok else None,
        "heap_trimmed": bool(setup.trim_heap and heap_ok),
        "python_heap_growth_kib": round((heap_end - heap_warm) / 1024, 1)
        if heap_end is not None and heap_warm is not None
        else None,
        "rss_per_batch": [[p, round(b / 2**20, 2)] for p, b in rss],
        "rss_untrimmed_per_batch_mib": [round(b / 2**20, 2) for b in rss_untrimmed],
        "native_heap_in_use_per_batch_mib": [round(h["in_use"] / 2**20, 2) for h in heap] if heap_ok else None,
        "passed": bool(ok),
        "criteria": "zero crashes, every piece accounted for, every record read back, RSS growth < 5 % after warm-up",
        "settings": {
            **asdict(setup),
            "executor": "kinematic cup, no arm",
            "perception": "oracle (ground truth), no scanner",
            "records": "one MCAP per batch, fsynced per pick, read back, then deleted",
        },
        "sim_time_s": round(sim_s, 1),
        "picks_per_sim_hour": round(3600.0 * picks / sim_s, 1) if sim_s else 0.0,
        "wall_time_s": round(time.perf_counter() - t0, 1),
        "note": "wall time on a machine shared with other jobs",
    }
    return ExperimentResult("soak", figures)
