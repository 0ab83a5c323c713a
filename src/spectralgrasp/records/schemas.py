"""The record's channels: one topic per kind of event, each with a JSON schema (Foxglove shows them).

MCAP (https://mcap.dev) with `json` message encoding and `jsonschema` schemas: Foxglove Studio
opens the file as it is and plots any numeric field; the pseudo-RGB of each scan uses Foxglove's
own `foxglove.CompressedImage` schema so its Image panel shows it. Timestamps (log time) are the
cell's simulated (or real) clock in nanoseconds, so a replay orders events as the cell saw them.

Topics, in the order a run writes them:
  /run/meta      once: the run's settings, the pieces and their fibres, the bins
  /scan          per scan: its index, sweep time, the cube's shape and wavelength range
  /scan/image    per scan with a cube: a pseudo-RGB PNG (three bands), not the cube itself
  /decision      per cycle: the objects perception reported and the pick it decided
  /pick          per pick: the PickRecord (outcome of the motion, what the cup carried, the
                 tool path downsampled) -- flushed and fsynced: a crash loses at most the pick
                 in progress
  /fault         per fault: the cause, the device, the safe-state steps taken, resumed or not
  /run/end       once, at the end: stop reason, times, every piece's outcome
"""

from __future__ import annotations

import json
import zlib

_NUM = {"type": "number"}
_STR = {"type": "string"}
_XY = {"type": ["array", "null"], "items": _NUM}

SCHEMAS: dict[str, dict] = {
    "/run/meta": {
        "title": "spectralgrasp.RunMeta",
        "type": "object",
        "properties": {
            "format": _STR,
            "started_utc": _STR,
            "settings": {"type": "object"},
            "pieces": {"type": "array", "items": {"type": "object"}},
            "bins": {"type": "object"},
        },
    },
    "/scan": {
        "title": "spectralgrasp.Scan",
        "type": "object",
        "properties": {
            "index": {"type": "integer"},
            "clock_s": _NUM,
            "sweep_s": _NUM,
            "cube_shape": {"type": ["array", "null"]},
            "wavelength_nm": _XY,
            "pieces_in_view": {"type": "integer"},
        },
    },
    "/scan/image": {  # Foxglove's well-known schema
        "title": "foxglove.CompressedImage",
        "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
            "frame_id": _STR,
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": _STR,
        },
    },
    "/decision": {
        "title": "spectralgrasp.Decision",
        "type": "object",
        "properties": {
            "cycle": {"type": "integer"},
            "clock_s": _NUM,
            "objects": {"type": "array", "items": {"type": "object"}},
            "object_id": {"type": ["integer", "null"]},
            "label": {"type": ["string", "null"]},
            "bin_name": {"type": ["string", "null"]},
            "suction_xy_mm": _XY,
            "reason": _STR,
        },
    },
    "/pick": {
        "title": "spectralgrasp.Pick",
        "type": "object",
        "properties": {
            "cycle": {"type": "integer"},
            "object_id": {"type": ["integer", "null"]},
            "label": {"type": ["string", "null"]},
            "bin_name": {"type": ["string", "null"]},
            "suction_xy_mm": _XY,
            "target_sample": {"type": ["string", "null"]},
            "carried": {"type": "array", "items": _STR},
            "ok": {"type": "boolean"},
            "reason": _STR,
            "start_s": _NUM,
            "duration_s": _NUM,
            "tracking_error_mm": _NUM,
            "path_mm": {"type": "array", "items": {"type": "array", "items": _NUM}},
        },
    },
    "/fault": {
        "title": "spectralgrasp.Fault",
        "type": "object",
        "properties": {
            "clock_s": _NUM,
            "during": _STR,
            "device": _STR,
            "error": _STR,
            "cause": _STR,
            "steps": {"type": "array", "items": _STR},
            "safe": {"type": "boolean"},
            "resumed": {"type": "boolean"},
        },
    },
    "/run/end": {
        "title": "spectralgrasp.RunEnd",
        "type": "object",
        "properties": {
            "stop_reason": _STR,
            "sim_time_s": _NUM,
            "wall_time_s": _NUM,
            "scans": {"type": "integer"},
            "n_success": {"type": "integer"},
            "failures": {"type": "object"},
            "accounted_for": {"type": "boolean"},
            "pieces": {"type": "array", "items": {"type": "object"}},
        },
    },
}

FORMAT = "spectralgrasp-run/1"


def schema_bytes(topic: str) -> bytes:
    return json.dumps(SCHEMAS[topic]).encode()


# Each message's own CRC-32 (unchunked MCAP carries none): the JSON object's last member,
# `"crc32": N`, over the object's bytes without it. Written by records.writer, checked by records.reader.
CRC_MEMBER = b', "crc32": '
_EMPTY_WITH_CRC = b'{"crc32": '


def with_crc(data: bytes) -> bytes:
    """A JSON object's bytes with its CRC-32 appended as its last member."""
    crc = str(zlib.crc32(data)).encode()
    return _EMPTY_WITH_CRC + crc + b"}" if data == b"{}" else data[:-1] + CRC_MEMBER + crc + b"}"


def without_crc(data: bytes) -> bytes | None:
    """The object's bytes without its CRC member, or None when the CRC does not match. Bytes without a
    CRC member (a record written before messages carried one) are returned as they are."""
    if data.startswith(_EMPTY_WITH_CRC):
        head, tail = b"{}", data[len(_EMPTY_WITH_CRC) :]
    else:
        before, sep, tail = data.rpartition(CRC_MEMBER)
        if not sep:
            return data
        head = before + b"}"
    if not tail.endswith(b"}") or not tail[:-1].isdigit():
        return None
    return head if zlib.crc32(head) == int(tail[:-1]) else None
