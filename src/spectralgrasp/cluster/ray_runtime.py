"""Connecting to a Ray cluster, and a throw-away loopback head for tests and benchmarks.

`ray_session(address)` is what `--ray ADDRESS|auto` does: it connects this process (the driver)
to a cluster someone started with `ray start` and disconnects at the end; the cluster keeps
running. It never starts a cluster itself: a command that silently spun up a private Ray instance
would hide a typo in the address and use whatever this machine has.

`LocalRayHead` runs `ray start --head --block` as a child process bound to 127.0.0.1 only, with a
fresh authentication token (Ray >= 2.5x refuses to start a head without one) and a small object
store, and stops it by its process id (never `ray stop`, which stops every Ray on the machine).
Two Ray quirks it handles: `--node-ip-address 127.0.0.1` alone is rewritten to the machine's
routable address unless RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 (then Ray binds loopback only), and the
token file must be found by the head, its workers and the driver, so the variables are set in this
process's environment for as long as the head runs.

Workers run in the Python environment their node was started from (`ray start` run from the
project's virtual environment on every node; docs/cluster.md). Ray's `uv run` hook, which a
driver started with `uv run` would otherwise trigger, is turned off: it uploads the current
folder to every node and builds a fresh environment there per session (6.9 GB here, minutes),
which is neither needed nor wanted for a package installed on the nodes. Set
RAY_ENABLE_UV_RUN_RUNTIME_ENV=1 to get it back.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Iterator

from spectralgrasp.errors import ClusterError

# One token for every head this process starts: Ray's driver caches the first token it loads.
_PROCESS_TOKEN = secrets.token_hex(32)
START_HINT = "start one with `ray start --head` (docs/cluster.md), or give its address, e.g. --ray 10.0.0.1:6379"


def _check_address(address: str) -> str:
    address = address.strip()
    if address == "auto":
        return address
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ClusterError(f"--ray {address!r}", "expected 'auto' or HOST:PORT of the Ray head's GCS", START_HINT)
    return address


def import_ray() -> Any:
    """`import ray`, with its `uv run` hook off unless RAY_ENABLE_UV_RUN_RUNTIME_ENV is set."""
    chosen = os.environ.get("RAY_ENABLE_UV_RUN_RUNTIME_ENV")
    import ray
    from ray._private import ray_constants

    if chosen is None:
        ray_constants.RAY_ENABLE_UV_RUN_RUNTIME_ENV = False
    return ray


@contextlib.contextmanager
def ray_session(address: str) -> Iterator[Any]:
    """Connect to the Ray cluster at `address` ('auto': the one `ray start` started on this machine)
    for the block; yields the `ray` module. An existing connection of this process is reused and
    left open."""
    ray = import_ray()

    if ray.is_initialized():
        yield ray
        return
    address = _check_address(address)
    try:
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    except (ConnectionError, TimeoutError, ValueError) as e:
        raise ClusterError(f"ray cluster {address!r}", f"cannot connect ({e})", START_HINT) from e
    try:
        yield ray
    finally:
        ray.shutdown()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_cli() -> str:
    beside = Path(sys.executable).with_name("ray")
    found = str(beside) if beside.exists() else shutil.which("ray")
    if not found:
        raise ClusterError("ray", "the `ray` command is not installed beside this Python", "uv sync")
    return found


class LocalRayHead:
    """A one-machine Ray cluster on loopback for the life of a `with` block (tests, benchmarks).

    `address` is what to pass to `ray_session` / `--ray`. `num_cpus` is the number of worker
    slots (tasks asking for one CPU each run that many at a time)."""

    ENV = ("RAY_AUTH_TOKEN_PATH", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "RAY_USAGE_STATS_ENABLED")

    def __init__(self, num_cpus: int = 2, object_store_bytes: int = 200_000_000, start_timeout_s: float = 180.0):
        self.num_cpus = int(num_cpus)
        self.object_store_bytes = int(object_store_bytes)
        self.start_timeout_s = float(start_timeout_s)
        self.address = ""
        self.startup_s = float("nan")
        self._proc: subprocess.Popen | None = None
        self._dir: Path | None = None
        self._saved: dict[str, str | None] = {}
        self._log: list[str] = []

    def __enter__(self) -> "LocalRayHead":
        # A short path: Ray's unix sockets live under it (limit ~107 characters).
        self._dir = Path(tempfile.mkdtemp(prefix="sg-ray-"))
        token = self._dir / "auth_token"
        token.write_text(_PROCESS_TOKEN)
        token.chmod(0o600)
        env = {
            "RAY_AUTH_TOKEN_PATH": str(token),
            "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
            "RAY_USAGE_STATS_ENABLED": "0",
        }
        self._saved = {k: os.environ.get(k) for k in self.ENV}
        os.environ.update(env)
        port = _free_port()
        cmd = [
            _ray_cli(),
            "start",
            "--head",
            "--block",
            "--node-ip-address",
            "127.0.0.1",
            "--port",
            str(port),
            "--num-cpus",
            str(self.num_cpus),
            "--num-gpus",
            "0",
            "--object-store-memory",
            str(self.object_store_bytes),
            "--include-dashboard=false",
            "--disable-usage-stats",
            "--temp-dir",
            str(self._dir / "t"),
        ]
        t0 = time.perf_counter()
        self._proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        started = threading.Event()

        def reader() -> None:
            assert self._proc is not None and self._proc.stdout is not None
            for line in self._proc.stdout:
                self._log.append(line)
                if "Ray runtime started" in line:
                    started.set()

        threading.Thread(target=reader, daemon=True).start()
        while not started.wait(0.5):
            if self._proc.poll() is not None or time.perf_counter() - t0 > self.start_timeout_s:
                tail = "".join(self._log[-15:])
                self.__exit__(None, None, None)
                raise ClusterError("local ray head", f"did not start within {self.start_timeout_s:.0f} s:\n{tail}")
        self.startup_s = time.perf_counter() - t0
        self.address = f"127.0.0.1:{port}"
        return self

    def __exit__(self, *exc: Any) -> None:
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            # `ray start --block` shuts its node down on SIGTERM; the session (process group) it
            # leads is killed afterwards in case a worker outlived it.
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=30)
        if proc is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        self._saved = {}
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None


__all__ = ["ray_session", "import_ray", "LocalRayHead", "START_HINT"]
