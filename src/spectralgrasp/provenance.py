"""What a figure needs beside it to be re-made: the machine, the commit, and how it was timed.

Every experiment and benchmark JSON carries `machine_info()` (CPU, cores, library versions, the
git commit and whether the work tree differed from it); timings come from `timed()` (median of
several runs after a warm-up, because the first run pays for compilation and caches).
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import time
from importlib import metadata
from typing import Any, Callable


def timed(fn: Callable[[], Any], runs: int = 5, warmup: int = 1) -> dict[str, Any]:
    """Run `fn` warmup + runs times; the statistics of the timed runs.

    >>> stats = timed(lambda: sum(range(1000)), runs=3)
    >>> stats["runs"], stats["min_s"] <= stats["median_s"] <= stats["max_s"]
    (3, True)
    """
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times), "runs": runs}


def machine_info() -> dict[str, Any]:
    """The CPU, its cores, the platform, the versions of the numerical libraries, and `git_state()`."""
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {"python": platform.python_version()}
    for dist in ("numpy", "numba", "scipy", "h5py"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(), "versions": versions, **git_state()}


def git_state() -> dict[str, Any]:
    """The commit the code runs at, and whether the work tree differs from it (None outside a clone)."""
    root = os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired):
        return {"git_commit": None, "git_dirty": None}
    if head.returncode != 0:
        return {"git_commit": None, "git_dirty": None}
    return {"git_commit": head.stdout.strip(), "git_dirty": bool(dirty.stdout.strip())}
