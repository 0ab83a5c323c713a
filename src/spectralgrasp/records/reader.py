"""Read a run record back, complete or cut short by a crash.

A complete file ends with MCAP's summary section and footer; a file whose writer was killed has
neither, and may end in a torn record. `read_record` therefore never seeks to the footer: it reads
the data section front to back with mcap's `StreamReader` (the non-seeking reader) and stops at the
first record that is incomplete, keeping everything before it. `RunLog.complete` says whether the
footer was there; `RunLog.cut_short` whether reading stopped at the end of an unfinished file
or at a torn record (dropped).

Damage is told apart from a crash. Each message carries its CRC-32 (records.writer): a message whose
bytes do not match it is listed in `RunLog.damaged` (its topic, sequence number and byte range) and
skipped, and reading goes on, so every intact pick after it is kept. A record that cannot be parsed in
a file that still ends with MCAP's closing magic was not cut short by a crash: it is reported as
damage at that byte, not as a run that did not finish. Records written before messages carried a
CRC are read as they were.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spectralgrasp.errors import RecordFormatError
from spectralgrasp.records.schemas import FORMAT, without_crc


@dataclass
class RunLog:
    path: str
    meta: dict[str, Any] = field(default_factory=dict)
    scans: list[dict[str, Any]] = field(default_factory=list)
    images: list[dict[str, Any]] = field(default_factory=list)  # /scan/image messages (base64 PNG)
    decisions: list[dict[str, Any]] = field(default_factory=list)
    picks: list[dict[str, Any]] = field(default_factory=list)  # one per pick, later updates merged in
    faults: list[dict[str, Any]] = field(default_factory=list)
    end: dict[str, Any] | None = None
    complete: bool = False  # the MCAP footer and closing magic are there (the writer finished)
    cut_short: bool = False  # no footer: the file ends mid-stream (a torn last record is dropped)
    messages: int = 0
    damaged: list[dict[str, Any]] = field(default_factory=list)  # messages whose CRC or framing is bad


def read_record(path: str | os.PathLike) -> RunLog:
    from mcap.exceptions import InvalidMagic, McapError
    from mcap.records import Channel, Footer, Message
    from mcap.stream_reader import StreamReader

    p = Path(path)
    if not p.is_file():
        raise RecordFormatError(str(p), "file", "does not exist", "give the .mcap a run wrote (--record)")
    log = RunLog(str(p))
    channels: dict[int, str] = {}
    by_cycle: dict[int, int] = {}
    saw_footer = False
    ends_with_magic = _ends_with_magic(p)
    with open(p, "rb") as f:
        try:
            reader = StreamReader(f, skip_magic=False, validate_crcs=True)
            it = reader.records
            while True:
                try:
                    r = next(it)
                except StopIteration:
                    log.complete = saw_footer  # the footer and the closing magic are both there
                    break
                except InvalidMagic:
                    raise
                except Exception as e:  # noqa: BLE001 -- EndOfFile, a short struct: a torn tail, or damage
                    if ends_with_magic:  # the writer finished: this is damage in the middle, not a crash
                        log.damaged.append({"at_byte": f.tell(), "what": f"unreadable record ({type(e).__name__})"})
                    else:
                        log.cut_short = True
                    break
                if isinstance(r, Channel):
                    channels[r.id] = r.topic
                elif isinstance(r, Message):
                    topic = channels.get(r.channel_id)
                    payload = _checked(r.data)
                    if payload is None:  # a bad CRC or not JSON: this message is damaged; the rest may not be
                        end = f.tell()
                        log.damaged.append(
                            {
                                "topic": topic,
                                "sequence": r.sequence,
                                "bytes": [max(0, end - len(r.data)), end],
                                "what": "the message's CRC-32 does not match its bytes",
                            }
                        )
                        continue
                    log.messages += 1
                    _add(log, topic, payload, by_cycle)
                elif isinstance(r, Footer):
                    saw_footer = True
        except McapError as e:
            raise RecordFormatError(str(p), "magic", f"not an MCAP file ({e})", "give the .mcap a run wrote") from None
    if log.meta.get("format") != FORMAT:
        raise RecordFormatError(
            str(p),
            "/run/meta",
            f"not a spectralgrasp run record (format {log.meta.get('format')!r})",
            "give the .mcap that `--record` wrote",
        )
    return log


MAGIC = b"\x89MCAP0\r\n"


def _ends_with_magic(p: Path) -> bool:
    with open(p, "rb") as f:
        f.seek(0, os.SEEK_END)
        if f.tell() < 2 * len(MAGIC):
            return False
        f.seek(-len(MAGIC), os.SEEK_END)
        return f.read() == MAGIC


def _checked(data: bytes) -> dict[str, Any] | None:
    """The message's JSON object, or None when its CRC-32 does not match or it is not a JSON object."""
    body = without_crc(data)
    if body is None:
        return None
    try:
        out = json.loads(body)
    except ValueError:
        return None
    return out if isinstance(out, dict) else None


def _add(log: RunLog, topic: str | None, m: dict[str, Any], by_cycle: dict[int, int]) -> None:
    if topic == "/run/meta":
        log.meta = m
    elif topic == "/scan":
        log.scans.append(m)
    elif topic == "/scan/image":
        log.images.append(m)
    elif topic == "/decision":
        log.decisions.append(m)
    elif topic == "/pick":
        key = (m.get("cycle"), m.get("start_s"))
        if m.get("update") and key in by_cycle:
            log.picks[by_cycle[key]] = {k: v for k, v in m.items() if k != "update"}
        else:
            by_cycle[key] = len(log.picks)
            log.picks.append(m)
    elif topic == "/fault":
        log.faults.append(m)
    elif topic == "/run/end":
        log.end = m
