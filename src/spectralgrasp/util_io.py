"""Small I/O helpers shared by every writer: atomic writes (no half-written files)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Iterator

from spectralgrasp.errors import FieldError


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
    for folder in (final.parent, *final.parent.parents):
        if folder.exists() and not folder.is_dir():
            raise FieldError(
                str(final), "(path)", f"{folder} is a file, not a folder", "write the output into a folder"
            )
    if final.is_dir():
        raise FieldError(str(final), "(path)", "is a folder", "give a file name")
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


# What h5py raises on a damaged file varies with where the damage is (object headers, B-trees, heaps).
HDF5_DAMAGE_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError, OverflowError, SystemError)


def checksummed_text(text: str):
    """A string attribute of fixed length: HDF5 keeps it in the object header, which the 1.10 format
    checksums, whereas h5py's default variable-length strings live in the global heap, which has no
    checksum. Read back, it is bytes (json.loads takes them as they are)."""
    import numpy as np

    return np.bytes_(text.encode("utf-8"))


def read_dataset(h5, name: str, error: type, source: str):
    """The whole dataset `name`; a failed Fletcher-32 chunk checksum (or other damage) raises `error`
    (a FieldError subclass) naming the dataset instead of h5py's OSError."""
    try:
        return h5[name][()]
    except HDF5_DAMAGE_ERRORS as e:
        if isinstance(e, error):
            raise
        # h5py reports a failed Fletcher-32 check as "filter returned failure during read"
        if "checksum" in str(e).lower() or ("filter" in str(e).lower() and getattr(h5[name], "fletcher32", False)):
            raise error(
                source,
                name,
                "checksum mismatch: the stored data is corrupt (flipped bits on disk or in a copy)",
                "copy the file again from its source, or re-record it",
            ) from None
        raise error(
            source, name, f"unreadable ({type(e).__name__}: {e})", "the file is damaged: copy it again"
        ) from None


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
    if isinstance(o, Mapping):  # e.g. experiments.result.ExperimentResult
        return dict(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
