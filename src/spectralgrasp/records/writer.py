"""The run recorder: appends every event of a sorting run to an MCAP file, crash-safe.

Crash safety: the MCAP writer runs unchunked (`use_chunking=False`): each message is one record
written straight after the previous one, never held back in a chunk buffer. After each pick (and
each fault, and at the end) the recorder flushes Python's buffer and `os.fsync`s the file, so what
a pick wrote is on the disk before the next pick starts. A `kill -9` (or a power cut after the
fsync) leaves a file whose end -- the summary section and footer that `finish()` writes -- is
missing, and perhaps a torn last record; `records.reader.read_record` reads such a prefix record
by record and stops at the first incomplete one, so at most the pick in progress is lost.

Integrity: unchunked MCAP has no data CRC (MCAP keeps CRCs per chunk), so each message carries its
own: the JSON object ends with `"crc32": N`, the CRC-32 of the message's bytes without that member
(`records.reader` checks it). A flipped byte in a message is then reported as a damaged message
instead of being read as data (a `bin:linen` that reads `bin:winen`).

The recorder is an event sink of `cell.loop.run_sorting` (`recorder=`): the loop calls `on_scan`,
`on_decision`, `on_pick`, `on_fault`, `on_end`. It holds no cube: a scan is written as its summary
and a pseudo-RGB PNG (three bands of the cube, or the RGB render), unless `keep_cubes` is set.
"""

from __future__ import annotations

import base64
import io
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from spectralgrasp.records.schemas import FORMAT, SCHEMAS, schema_bytes, with_crc
from spectralgrasp.util_io import _json_default

PATH_POINTS = 200  # tool path points kept per pick (downsampled evenly; the ends always kept)


def _finite(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if np.isfinite(o) else None
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    return o


def _ns(clock_s: float) -> int:
    return max(0, int(round(clock_s * 1e9)))


def pseudo_rgb(cube: Any) -> np.ndarray | None:
    """(H, W, 3) uint8 from a cube (bands nearest 640/550/460 nm; three spread bands outside the
    visible) or an RGB image; None if it has no reflectance."""
    refl = getattr(cube, "reflectance", None)
    if refl is None:
        return None
    refl = np.asarray(refl, dtype=np.float32)
    if refl.ndim != 3 or refl.shape[-1] < 1:
        return None
    nb = refl.shape[-1]
    if nb == 3:
        idx = [0, 1, 2]
    else:
        wl = np.asarray(getattr(cube, "wavelength_nm", np.arange(nb)), float)
        if wl.min() <= 460 and wl.max() >= 640:
            idx = [int(np.argmin(abs(wl - w))) for w in (640.0, 550.0, 460.0)]
        else:
            idx = [int(nb * f) for f in (0.8, 0.5, 0.2)]
    rgb = np.nan_to_num(refl[..., idx], nan=0.0)
    hi = float(np.percentile(rgb, 99.5)) if rgb.size else 1.0
    return (np.clip(rgb / max(hi, 1e-6), 0.0, 1.0) * 255).astype(np.uint8)


def _png(rgb: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return buf.getvalue()


def _downsample(path: np.ndarray | None, n: int = PATH_POINTS) -> list[list[float]]:
    if path is None or len(path) == 0:
        return []
    p = np.asarray(path, float)
    if len(p) > n:
        p = p[np.unique(np.linspace(0, len(p) - 1, n).round().astype(int))]
    return np.round(p, 2).tolist()


def pick_payload(rec) -> dict[str, Any]:
    """A loop.PickRecord as the /pick message."""
    return {
        "cycle": rec.cycle,
        "object_id": rec.object_id,
        "label": rec.label,
        "bin_name": rec.bin_name,
        "suction_xy_mm": list(rec.suction_xy_mm) if rec.suction_xy_mm is not None else None,
        "target_sample": rec.target_sample,
        "carried": list(rec.carried),
        "ok": bool(rec.ok),
        "reason": rec.reason,
        "verified": rec.verified,
        "start_s": float(rec.start_s),
        "duration_s": float(rec.duration_s),
        "tracking_error_mm": float(rec.tracking_error_mm),
        "path_mm": _downsample(rec.path_mm),
    }


class RunRecorder:
    """Append a run's events to `path` (MCAP); see the module docstring."""

    def __init__(
        self,
        path: str | os.PathLike,
        settings: dict[str, Any] | None = None,
        cell=None,
        bins: dict[str, str] | None = None,
        keep_cubes: bool = False,
        images: bool = True,
    ):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, use_chunking=False, compression=CompressionType.NONE)
        self._w.start(profile="", library="spectralgrasp")
        self._ch: dict[str, int] = {}
        for topic in SCHEMAS:
            sid = self._w.register_schema(SCHEMAS[topic]["title"], "jsonschema", schema_bytes(topic))
            self._ch[topic] = self._w.register_channel(topic, "json", sid)
        self.keep_cubes = keep_cubes
        self.images = images
        self._seq = 0
        self._last_ns = 0
        self.closed = False
        self.picks_synced = 0
        meta = {
            "format": FORMAT,
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "settings": settings or {},
            "bins": bins or {},
            "pieces": [],
        }
        if cell is not None:
            meta["pieces"] = [{"sample_id": p.sample_id, "fibre": p.fibre} for p in cell.scene0.pieces]
        self._write("/run/meta", meta, 0.0)
        self.sync()

    # -- low level ------------------------------------------------------------------------------
    def _write(self, topic: str, payload: dict[str, Any], clock_s: float) -> None:
        t = max(_ns(clock_s), self._last_ns)  # never backwards: the loop's clock may be read before an update
        self._last_ns = t
        try:
            data = json.dumps(payload, default=_json_default, allow_nan=False).encode()
        except ValueError:  # a NaN or inf (a failed measurement): JSON has none, write null
            data = json.dumps(_finite(payload), default=_json_default, allow_nan=False).encode()
        data = with_crc(data)
        self._w.add_message(self._ch[topic], log_time=t, data=data, publish_time=t, sequence=self._seq)
        self._seq += 1

    def sync(self) -> None:
        """Flush and fsync: everything written so far survives a crash."""
        self._f.flush()
        os.fsync(self._f.fileno())

    # -- the loop's events ----------------------------------------------------------------------
    def on_scan(self, index: int, clock_s: float, sweep_s: float, feed) -> None:
        cube = feed.cube
        shape = list(np.shape(cube.reflectance)) if cube is not None and hasattr(cube, "reflectance") else None
        wl = None
        if cube is not None and getattr(cube, "wavelength_nm", None) is not None:
            w = np.asarray(cube.wavelength_nm, float)
            wl = [float(w.min()), float(w.max())] if w.size else None
        n_view = len(feed.scene.pieces) if feed.scene is not None else 0
        grid = None
        if cube is not None and getattr(cube, "x_mm", None) is not None:
            x, y = np.asarray(cube.x_mm, float), np.asarray(cube.y_mm, float)
            grid = [float(x[0]), float(x[-1]), int(x.size), float(y[0]), float(y[-1]), int(y.size)]
        self._write(
            "/scan",
            {
                "index": index,
                "clock_s": clock_s,
                "sweep_s": float(sweep_s),
                "cube_shape": shape,
                "wavelength_nm": wl,
                "pieces_in_view": n_view,
                "grid_mm": grid,
            },
            clock_s,
        )
        if self.images and cube is not None:
            rgb = pseudo_rgb(cube)
            if rgb is not None:
                t = _ns(clock_s)
                self._write(
                    "/scan/image",
                    {
                        "timestamp": {"sec": t // 10**9, "nsec": t % 10**9},
                        "frame_id": "table",
                        "format": "png",
                        "data": base64.b64encode(_png(rgb)).decode(),
                    },
                    clock_s,
                )
        if self.keep_cubes and cube is not None:  # the full cube, as float16 bands, on request only
            self._write(
                "/scan",
                {
                    "index": index,
                    "clock_s": clock_s,
                    "sweep_s": float(sweep_s),
                    "cube_shape": shape,
                    "cube_f16_b64": base64.b64encode(np.asarray(cube.reflectance, np.float16).tobytes()).decode(),
                },
                clock_s,
            )

    def on_decision(self, cycle: int, clock_s: float, objects, decision) -> None:
        objs = [
            {
                "object_id": o.object_id,
                "label": o.label,
                "centroid_mm": [float(v) for v in o.centroid_mm],
                "suction": len(o.suction),
                "reason": getattr(o, "reason", ""),
            }
            for o in objects
        ]
        xy = decision.suction_xy_mm
        self._write(
            "/decision",
            {
                "cycle": cycle,
                "clock_s": clock_s,
                "objects": objs,
                "object_id": decision.object_id,
                "label": decision.label,
                "bin_name": decision.bin_name,
                "suction_xy_mm": [float(v) for v in xy] if xy is not None else None,
                "reason": decision.reason or "",
            },
            clock_s,
        )

    def on_pick(self, rec) -> None:
        self._write("/pick", pick_payload(rec), rec.start_s + rec.duration_s)
        self.sync()
        self.picks_synced += 1

    def on_verified(self, rec) -> None:
        """The next scan said whether the last pick's piece is gone: appended as a /pick update."""
        self._write("/pick", {**pick_payload(rec), "update": "verified"}, rec.start_s + rec.duration_s)

    def on_fault(self, fault: dict[str, Any]) -> None:
        self._write("/fault", fault, fault.get("clock_s", 0.0))
        self.sync()

    def on_end(self, result) -> None:
        pieces = [
            {
                "sample_id": p.sample_id,
                "fibre": p.fibre,
                "where": p.where,
                "success": p.success,
                "cause": p.cause,
                "detail": p.detail,
                "attempts": p.attempts,
            }
            for p in result.pieces
        ]
        self._write(
            "/run/end",
            {
                "stop_reason": result.stop_reason,
                "sim_time_s": result.sim_time_s,
                "wall_time_s": result.wall_time_s,
                "scans": result.scans,
                "n_success": result.n_success,
                "failures": result.failures(),
                "accounted_for": result.accounted_for,
                "pieces": pieces,
                "picks_per_hour": result.picks_per_hour,
            },
            result.sim_time_s,
        )
        self.sync()

    def close(self) -> None:
        """Write the summary and footer (a complete, indexed MCAP file)."""
        if self.closed:
            return
        self._w.finish()
        self.sync()
        self._f.close()
        self.closed = True

    def __enter__(self) -> "RunRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
