"""How the cluster tests launch 2 gloo processes with torchrun, in one place.

`run_torchrun` retries once, from scratch, when a rank aborted with "terminate called without an
active exception" (a C++ thread destroyed while still running). Seen twice in ~25 suite runs on
2026-12-15, once in each torchrun test, in the non-writing rank, after the work was done, and not
reproduced in 30 deliberate reruns (quiet or loaded machine, ranks reaching the teardown seconds
apart): a teardown race in torch's gloo threads (compare pytorch/pytorch PR 179291), not what the
tests check. Any other failure, or a second abort, still fails the test.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
TEARDOWN_ABORT = "terminate called without an active exception"


def clean_env() -> dict[str, str]:
    """This environment without an outer torchrun's variables, one OpenMP thread per rank."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(k, None)
    return env


def run_torchrun(args: list[str], outputs: list[Path], timeout: float) -> subprocess.CompletedProcess:
    """`torchrun` on 2 processes with `args`; `outputs` (files or folders) are removed before a retry."""

    def run():
        return subprocess.run(TORCHRUN + args, env=clean_env(), capture_output=True, text=True, timeout=timeout)

    r = run()
    if r.returncode != 0 and TEARDOWN_ABORT in r.stderr:
        for p in outputs:
            shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
        r = run()
    return r
