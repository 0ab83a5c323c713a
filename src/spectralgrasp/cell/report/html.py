"""HTML report and rerun recording of one sorting run (see the package docstring)."""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from spectralgrasp.cell.layout import CellLayout
from spectralgrasp.util_io import atomic_path


@dataclass
class CellRun:
    """Everything the report shows (pictures as uint8 arrays; positions in the table frame, mm)."""

    title: str
    result: Any  # cell.loop.SortingResult
    layout: CellLayout
    bins: dict[str, str]
    perception_name: str
    executor_name: str
    pseudo_rgb: np.ndarray | None = None  # first scan
    grid_mm: tuple[np.ndarray, np.ndarray] | None = None  # (x_mm, y_mm) of the first scan's image
    objects: Sequence[Any] = ()  # first perception's DetectedObjects
    decision: Any = None  # first perception's PickDecision
    renders: dict[str, np.ndarray] = field(default_factory=dict)  # "before (overview)" -> picture
    timings_s: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _png(path: Path, img: np.ndarray) -> str:
    from spectralgrasp.cube.cubefile import save_png

    save_png(path, np.ascontiguousarray(img))
    return path.name


def _savefig(fig, path: Path) -> str:
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path.name


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def objects_figure(run: CellRun, path: Path) -> str | None:
    """Segments (outlines), labels and suction points of the first perception over its pseudo-RGB."""
    if run.pseudo_rgb is None or run.grid_mm is None:
        return None
    plt = _plt()
    x, y = run.grid_mm
    fig, ax = plt.subplots(figsize=(4.6, 7.0), dpi=110)
    ext = (float(x[0]), float(x[-1]), float(y[-1]), float(y[0]))
    ax.imshow(run.pseudo_rgb, extent=ext)
    for o in run.objects:
        m = np.asarray(o.mask)
        if m.shape == run.pseudo_rgb.shape[:2] and m.any():
            ax.contour(x, y, m.astype(float), levels=[0.5], colors=["#ffd400"], linewidths=0.8)
        lab = o.label.split("/")[0] if o.label else "?"
        ax.text(
            o.centroid_mm[0],
            o.centroid_mm[1] - 18,
            f"{lab} {o.confidence:.2f}",
            color="w",
            fontsize=6,
            ha="center",
            bbox=dict(fc="k", alpha=0.5, lw=0, pad=0.5),
        )
        for k, s in enumerate(o.suction):
            ax.plot(
                *s.xy_mm,
                "o",
                ms=4 if k == 0 else 2.5,
                mfc="#00e5ff" if s.footprint_fits else "#ff4d4d",
                mec="k",
                mew=0.4,
            )
    d = run.decision
    if d is not None and d.suction_xy_mm is not None:
        ax.add_patch(plt.Circle(d.suction_xy_mm, 15.0, fill=False, ec="#00ff66", lw=1.5))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title("segments, labels, suction points (first scan)", fontsize=8)
    fig.tight_layout()
    return _savefig(fig, path)


def path_figure(run: CellRun, path: Path) -> str:
    """Top view of the cell: pick area, field of view, bins, robot base, the tool's path, the picks."""
    plt = _plt()
    lay = run.layout
    fig, ax = plt.subplots(figsize=(5.0, 6.2), dpi=110)
    x0, x1, y0, y1 = lay.table_mm
    ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fc="#eeeeee", ec="#999999"))
    fx0, fx1, fy0, fy1 = lay.field_of_view_mm
    ax.add_patch(
        plt.Rectangle((fx0, fy0), fx1 - fx0, fy1 - fy0, fill=False, ec="#3b5bdb", ls="--", label="PRISM field of view")
    )
    for b in lay.bins:
        ax.add_patch(
            plt.Rectangle(
                (b.centre_mm[0] - b.size_mm[0] / 2, b.centre_mm[1] - b.size_mm[1] / 2),
                *b.size_mm,
                fill=False,
                ec="#2f9e44",
                lw=1.5,
            )
        )
        ax.text(*b.centre_mm, b.name, ha="center", va="center", fontsize=7, color="#2f9e44")
    ax.plot(*lay.robot_base_mm[:2], "ks", ms=8, label="robot base")
    paths = [r.path_mm for r in run.result.picks if r.path_mm is not None and len(r.path_mm)]
    for k, p in enumerate(paths):
        ax.plot(p[:, 0], p[:, 1], "-", lw=0.7, color=plt.cm.viridis(k / max(1, len(paths) - 1)), alpha=0.8)
    for r in run.result.picks:
        if r.suction_xy_mm is not None:
            ax.plot(*r.suction_xy_mm, "x", color="#c92a2a" if (not r.ok or r.verified == "still there") else "k", ms=4)
    ax.set_aspect("equal")
    ax.set_xlim(x0 - 20, x1 + 20)
    ax.set_ylim(y0 - 20, y1 + 20)
    ax.set_xlabel("x (mm, table frame)")
    ax.set_ylabel("y (mm)")
    ax.legend(fontsize=6, loc="upper left")
    ax.set_title("tool path (colour: pick order), pick points", fontsize=8)
    fig.tight_layout()
    return _savefig(fig, path)


def outcome_rows(result, bins: dict[str, str]) -> list[dict[str, Any]]:
    rows = {}
    for p in result.pieces:
        r = rows.setdefault(
            p.fibre, {"material": p.fibre, "bin": bins.get(p.fibre, "-"), "pieces": 0, "in_bin": 0, "causes": {}}
        )
        r["pieces"] += 1
        r["in_bin"] += int(p.success)
        if not p.success:
            r["causes"][p.cause] = r["causes"].get(p.cause, 0) + 1
    return [rows[k] for k in sorted(rows)]


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"


CSS = """body{font-family:system-ui,sans-serif;margin:24px;max-width:1200px;color:#222}
h1{font-size:22px}h2{font-size:17px;margin-top:28px;border-bottom:1px solid #ddd}
table{border-collapse:collapse;font-size:13px;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#f3f3f3}.figs{display:flex;flex-wrap:wrap;gap:14px}.figs figure{margin:0}
figcaption{font-size:12px;color:#555}img{max-width:560px;border:1px solid #ddd}.ok{color:#2b8a3e}.bad{color:#c92a2a}
.note{font-size:12px;color:#555}"""


def write_report(folder: Path, run: CellRun) -> Path:
    """index.html + pictures in `folder`; returns the page's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    res = run.result
    figs = []
    if run.pseudo_rgb is not None:
        figs.append(("pseudo-RGB of the first scan (corrected cube)", _png(folder / "pseudo_rgb.png", run.pseudo_rgb)))
    name = objects_figure(run, folder / "objects.png")
    if name:
        figs.append(
            ("segments (yellow), labels and confidence, suction points (cyan: cup fits), the first pick (green)", name)
        )
    for k, (cap, img) in enumerate(run.renders.items()):
        figs.append((f"MuJoCo render: {cap}", _png(folder / f"render_{k}.png", img)))
    figs.append(("the arm's path", path_figure(run, folder / "arm_path.png")))
    n = len(res.pieces)
    ok = res.n_success
    fails = res.failures()
    mat_rows = [
        (
            r["material"],
            r["bin"],
            r["pieces"],
            r["in_bin"],
            f"{100 * r['in_bin'] / max(1, r['pieces']):.0f} %",
            ", ".join(f"{k}: {v}" for k, v in sorted(r["causes"].items())) or "-",
        )
        for r in outcome_rows(res, run.bins)
    ]
    piece_rows = [
        (p.sample_id, p.fibre, p.where, "yes" if p.success else "no", p.cause or "-", p.detail, p.attempts)
        for p in res.pieces
    ]
    pick_rows = [
        (
            r.cycle,
            r.label or "-",
            r.bin_name or "-",
            "-" if r.suction_xy_mm is None else f"({r.suction_xy_mm[0]:.0f}, {r.suction_xy_mm[1]:.0f})",
            r.target_sample or "-",
            ", ".join(r.carried) or "-",
            r.verified or ("not run: " + r.reason if not r.ok else "-"),
            f"{r.duration_s:.2f}",
            f"{r.tracking_error_mm:.2f}",
        )
        for r in res.picks
    ]
    timing_rows = [(k, f"{v:.2f}") for k, v in run.timings_s.items()]
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(run.title)}</title><style>{CSS}</style></head><body>
<h1>{html.escape(run.title)}</h1>
<p><b class="{"ok" if ok == n else "bad"}">{ok} of {n} pieces in their material's bin</b>; stopped: {html.escape(res.stop_reason)};
{len(res.picks)} picks, {res.scans} scans, {res.sim_time_s:.1f} s simulated ({res.picks_per_hour:.0f} picks per hour),
every piece accounted for: {"yes" if res.accounted_for else "NO"}.</p>
<p class="note">Perception: {html.escape(run.perception_name)}. Robot: {html.escape(run.executor_name)}.
{" ".join(html.escape(s) for s in run.notes)}</p>
<h2>Outcome per material</h2>{_table(["material", "bin", "pieces", "in its bin", "success", "failures"], mat_rows)}
<p>Failures: {html.escape(", ".join(f"{k} {v}" for k, v in fails.items()))}</p>
<h2>Pictures</h2><div class="figs">{"".join(f'<figure><img src="{f}"><figcaption>{html.escape(c)}</figcaption></figure>' for c, f in figs)}</div>
<h2>Picks</h2>{_table(["#", "label", "bin", "suction point (mm)", "piece under the cup (truth)", "carried (truth)", "next scan", "time (s)", "tracking error (mm)"], pick_rows)}
<h2>Every piece</h2>{_table(["piece", "material", "ended", "success", "cause", "detail", "picks at it"], piece_rows)}
<h2>Timings (wall clock, this machine)</h2>{_table(["step", "s"], timing_rows)}
</body></html>"""
    out = folder / "index.html"
    with atomic_path(out) as tmp:
        Path(tmp).write_text(page, encoding="utf-8")
    return out


def write_rerun(path: Path, run: CellRun) -> Path:
    """The run as a rerun-sdk recording (.rrd): pictures, the tool path in 3-D (m), one step per pick."""
    import rerun as rr

    path = Path(path)
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream("spectralgrasp_cell")
        rec.save(str(tmp))  # the file sink first: everything logged below streams into it
        _log_run(rr, rec, run)
        rec.flush()
        rec.disconnect()
    return path


def _log_run(rr, rec, run: CellRun) -> None:
    if run.pseudo_rgb is not None:
        rec.log("scan/pseudo_rgb", rr.Image(run.pseudo_rgb), static=True)
    for k, (cap, img) in enumerate(run.renders.items()):
        rec.log(f"renders/{k}", rr.Image(img), static=True)
        rec.log(f"renders/{k}/caption", rr.TextDocument(cap), static=True)
    for b in run.layout.bins:
        c = np.array([*b.centre_mm, b.wall_height_mm / 2]) * 1e-3
        rec.log(
            f"cell/bins/{b.name}",
            rr.Boxes3D(
                centers=[c],
                half_sizes=[[b.size_mm[0] / 2e3, b.size_mm[1] / 2e3, b.wall_height_mm / 2e3]],
                labels=[b.name],
            ),
            static=True,
        )
    for r in run.result.picks:
        rec.set_time("pick", sequence=int(r.cycle))
        if r.path_mm is not None and len(r.path_mm):
            rec.log("cell/tool_path", rr.LineStrips3D([np.asarray(r.path_mm) * 1e-3]))
        if r.suction_xy_mm is not None:
            rec.log(
                "cell/pick_point",
                rr.Points3D(
                    [[r.suction_xy_mm[0] * 1e-3, r.suction_xy_mm[1] * 1e-3, 0.0]], radii=0.008, labels=[r.label or "?"]
                ),
            )
        rec.log("pick/duration_s", rr.Scalars(float(r.duration_s)))
        rec.log("pick/tracking_error_mm", rr.Scalars(float(r.tracking_error_mm)))
