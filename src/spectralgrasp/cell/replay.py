"""Rebuild a run's report from its record: `spectralgrasp replay RECORD -o report/`.

The record (records.writer; read by records.reader) holds every pick, fault and, when the run finished, every piece's
outcome. `replay` turns it back into the loop's own types (cell.loop.PickRecord, PieceOutcome,
SortingResult) and hands them to the cell's report builder (cell.report.write_report: the same page
a live run writes, from the record alone -- no MuJoCo renders, which need the live cell), plus
`run.json` with the same figures. A record cut short by a crash has picks but no final accounting:
the page says so, and each piece is listed as "unknown" (never guessed).
"""

from __future__ import annotations

import base64
import io
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from spectralgrasp.records.reader import RunLog, read_record
from spectralgrasp.util_io import write_json


def _result(log: RunLog):
    from spectralgrasp.cell.loop import PickRecord, PieceOutcome, SortingResult

    class ReplayedResult(SortingResult):
        """A SortingResult rebuilt from a record; not accounted for when the record was cut short."""

        complete: bool = True

        @property
        def accounted_for(self) -> bool:
            return self.complete and super().accounted_for

        def failures(self) -> dict[str, int]:
            out = super().failures() if self.complete else {}
            return out

    picks = []
    for m in log.picks:
        path = np.asarray(m.get("path_mm") or np.zeros((0, 3)), float).reshape(-1, 3)
        picks.append(
            PickRecord(
                m["cycle"],
                m.get("object_id"),
                m.get("label"),
                m.get("bin_name"),
                tuple(m["suction_xy_mm"]) if m.get("suction_xy_mm") is not None else None,
                m.get("target_sample"),
                tuple(m.get("carried", ())),
                bool(m.get("ok", False)),
                m.get("reason", ""),
                m.get("verified", ""),
                float(m.get("start_s") or 0.0),
                float(m.get("duration_s") or 0.0),
                float(m.get("tracking_error_mm") or 0.0),
                path,
            )
        )
    end = log.end
    if end is not None:
        pieces = [
            PieceOutcome(
                p["sample_id"],
                p["fibre"],
                p["where"],
                bool(p["success"]),
                p.get("cause"),
                p.get("detail", ""),
                int(p.get("attempts", 0)),
            )
            for p in end["pieces"]
        ]
        res = ReplayedResult(
            pieces, picks, end["stop_reason"], float(end["sim_time_s"]), float(end["wall_time_s"]), int(end["scans"])
        )
    else:
        pieces = [
            PieceOutcome(
                p["sample_id"],
                p["fibre"],
                "unknown",
                False,
                None,
                "the record ends before the run's final accounting",
                0,
            )
            for p in log.meta.get("pieces", [])
        ]
        t = max((p.start_s + p.duration_s for p in picks), default=0.0)
        why = (
            "record damaged: read up to the damage (see the notes)"
            if log.damaged and not log.cut_short
            else "record cut short (the run did not finish)"
        )
        res = ReplayedResult(pieces, picks, why, t, 0.0, len(log.scans))
        res.complete = False
    return res


def _first_image(log: RunLog):
    from PIL import Image

    if not log.images:
        return None, None
    rgb = np.asarray(Image.open(io.BytesIO(base64.b64decode(log.images[0]["data"]))).convert("RGB"))
    grid = next((s.get("grid_mm") for s in log.scans if s.get("grid_mm")), None)
    if grid is None:
        return rgb, None
    x0, x1, nx, y0, y1, ny = grid
    return rgb, (np.linspace(x0, x1, int(nx)), np.linspace(y0, y1, int(ny)))


def summary(log: RunLog, res) -> dict[str, Any]:
    return {
        "record": log.path,
        "complete": log.complete,
        "cut_short": log.cut_short,
        "damaged": log.damaged,
        "finished": log.end is not None,
        "settings": log.meta.get("settings", {}),
        "started_utc": log.meta.get("started_utc"),
        "picks": len(res.picks),
        "picks_ok": sum(r.ok for r in res.picks),
        "scans": len(log.scans),
        "faults": log.faults,
        "stop_reason": res.stop_reason,
        "sim_time_s": res.sim_time_s,
        "n_success": res.n_success if log.end is not None else None,
        "failures": res.failures() if log.end is not None else None,
        "accounted_for": bool(res.accounted_for),
        "pieces": [p.__dict__ for p in res.pieces],
        "pick_records": [{k: v for k, v in m.items() if k != "path_mm"} for m in log.picks],
    }


def replay(record: str | Path, out_dir: str | Path) -> dict[str, Any]:
    """Write `out_dir/index.html` (cell.report) and `out_dir/run.json`; return the summary."""
    from spectralgrasp.cell.layout import CellLayout
    from spectralgrasp.cell.report import CellRun, write_report

    log = read_record(record)
    res = _result(log)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rgb, grid = _first_image(log)
    d0 = log.decisions[0] if log.decisions else None
    decision = SimpleNamespace(suction_xy_mm=tuple(d0["suction_xy_mm"])) if d0 and d0.get("suction_xy_mm") else None
    settings = log.meta.get("settings", {})
    notes = [
        f"Replayed from {Path(record).name} ({log.messages} messages; "
        f"{'complete file' if log.complete else 'no footer: the run was cut short, read up to its last whole record'})."
    ]
    for d in log.damaged:
        where = f"bytes {d['bytes'][0]}-{d['bytes'][1]}" if "bytes" in d else f"byte {d['at_byte']}"
        what = f"message {d['sequence']} on {d['topic']}" if "topic" in d else "a record"
        notes.append(f"DAMAGED: {what} at {where} ({d['what']}); skipped, the rest was read.")
    for f in log.faults:
        notes.append(
            f"Fault at {f['clock_s']:.1f} s during {f['during']} ({f['cause']}): {f['error']} -> "
            f"{'; '.join(f['steps'])}; {'resumed' if f['resumed'] else 'stopped'}."
        )
    run = CellRun(
        title=f"Sorting run (replayed): {settings.get('title', Path(record).stem)}",
        result=res,
        layout=CellLayout(),
        bins=log.meta.get("bins", {}),
        perception_name=str(settings.get("perception", "?")),
        executor_name=str(settings.get("executor", "?")),
        pseudo_rgb=rgb,
        grid_mm=grid,
        objects=(),
        decision=decision,
        notes=notes,
    )
    page = write_report(out, run)
    s = summary(log, res)
    s["report"] = str(page)
    write_json(out / "run.json", s)
    return s
