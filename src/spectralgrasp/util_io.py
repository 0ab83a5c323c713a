"""Small I/O helpers shared by every writer: atomic writes (no half-written files)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator


def _file_mode() -> int:
    """The mode a plain open() would give a new file (mkstemp's are private, 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_FILE_MODE = _file_mode()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds.

    A crash or exception while writing leaves any previous file untouched and no partial file.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".part", dir=final.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.is_file():
            os.chmod(tmp_path, _FILE_MODE)
        os.replace(tmp_path, final)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def open_hdf5(path: str | os.PathLike, error: type, empty_fix: str = ""):
    """Open an HDF5 file for reading, or raise `error` (a FieldError subclass) naming the file:
    missing, empty, or not HDF5. The caller closes the returned h5py.File (use `with`)."""
    import h5py

    src = str(path)
    if not os.path.exists(src):
        raise error(src, "(file)", "does not exist")
    if os.path.getsize(src) == 0:
        raise error(src, "(file)", "is empty", empty_fix)
    try:
        return h5py.File(src, "r")
    except OSError as e:
        raise error(src, "(file)", f"not a readable HDF5 file ({e})") from e


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write `obj` as indented JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
