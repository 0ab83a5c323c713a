"""The sorting run's report: an HTML page with pictures, and an optional rerun recording.

`write_report(folder, run)` writes `index.html` and its pictures beside it (relative links, so the
folder opens in any browser and can be zipped): the first scan's pseudo-RGB; segments, labels and
suction points of the first perception; MuJoCo renders of the cell before and after; the arm's
path over the cell's layout; the per-material outcome table (every piece, where it ended, why); the
picks; the timings. `write_rerun(path, run)` saves the same run as a rerun-sdk recording (`.rrd`:
`rerun out.rrd` to replay): the cell's pictures, the tool path in 3-D, one time step per pick.
"""

from spectralgrasp.cell.report.html import CellRun, write_report, write_rerun

__all__ = ["CellRun", "write_report", "write_rerun"]
