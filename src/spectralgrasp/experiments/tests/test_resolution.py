"""The resolution experiment (USAF 1951 through the simulated PRISM), quick version."""

import json

import numpy as np
import pytest

from spectralgrasp.experiments import resolution

# What the seeded quick run resolves (lp/mm, the USAF element; x, y): 330 mm: 0.707 (-1, 4), 0.630
# (-1, 3); 600 mm: 0.397 (-2, 5) in both. The tests allow one element (a factor 2^(1/6)) below.
MEASURED_LP_PER_MM = {330.0: (0.707, 0.630), 600.0: (0.397, 0.397)}
ONE_ELEMENT = 2 ** (1 / 6)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    path = tmp_path_factory.mktemp("res") / "resolution.json"
    out = resolution.run(path, quick=True)
    return path, out


def test_json_and_png_are_written(result):
    path, out = result
    assert path.with_suffix(".png").stat().st_size > 1000
    on_disk = json.loads(path.read_text())
    assert on_disk["experiment"] == "resolution"
    for key in ("heights", "paper", "criterion", "rig", "notes", "summary"):
        assert key in on_disk
    assert [p["lp_per_mm"] for p in on_disk["paper"]] == [4.0, 3.56, 2.24, 1.78, 1.41]
    assert [p["min_resolvable_mm"] for p in on_disk["paper"]] == [0.13, 0.14, 0.22, 0.28, 0.35]
    for h in on_disk["heights"]:
        for key in (
            "working_height_mm",
            "lp_per_mm_x",
            "lp_per_mm_y",
            "lp_per_mm",
            "min_resolvable_mm",
            "group",
            "element",
            "paper_lp_per_mm",
            "nadir_pixel_mm",
            "elements",
        ):
            assert key in h


def test_resolution_does_not_improve_with_height(result):
    _, out = result
    rows = sorted(out["heights"], key=lambda r: r["working_height_mm"])
    assert len(rows) >= 2
    for key in ("lp_per_mm_x", "lp_per_mm_y", "lp_per_mm"):
        vals = [r[key] for r in rows]
        assert all(v is not None for v in vals), key
        assert all(a >= b for a, b in zip(vals, vals[1:])), (key, vals)
    # Limited by the sampling (never beyond the grid's Nyquist frequency), and within one element of
    # what the quick run measures now.
    assert sorted(MEASURED_LP_PER_MM) == [r["working_height_mm"] for r in rows]
    for r in rows:
        mx, my = MEASURED_LP_PER_MM[r["working_height_mm"]]
        assert mx / ONE_ELEMENT * 0.999 <= r["lp_per_mm_x"] <= r["nyquist_lp_per_mm"]["x"]
        assert my / ONE_ELEMENT * 0.999 <= r["lp_per_mm_y"] <= r["nyquist_lp_per_mm"]["y"]
        assert r["lp_per_mm"] == min(r["lp_per_mm_x"], r["lp_per_mm_y"])
        assert r["min_resolvable_mm"] == pytest.approx(1.0 / (2.0 * r["lp_per_mm"]))


def test_coarse_elements_have_high_contrast_and_fine_ones_none(result):
    _, out = result
    for r in out["heights"]:
        c = {(e["group"], e["element"], e["orientation"]): e["contrast_median"] for e in r["elements"]}
        # measured: 0.89 / 0.89 at 330 mm, 0.71 / 0.62 at 600 mm
        assert c[(-2, 1, "bars_along_y")] > 0.65 and c[(-2, 1, "bars_along_x")] > 0.55
        fine = [v for (g, _, _), v in c.items() if g == 2]
        assert max(fine) < resolution.CONTRAST_THRESHOLD


def test_limit_stops_at_the_first_failure_and_at_nyquist():
    els = [{"group": 0, "element": e, "orientation": "bars_along_y"} for e in (1, 2, 3)]
    lim = resolution.resolved_limit(els, [0.5, 0.1, 0.9], ("bars_along_y",))
    assert (lim["group"], lim["element"]) == (0, 1)
    assert resolution.resolved_limit(els, [0.1, 0.5, 0.9], ("bars_along_y",)) is None
    assert np.isclose(lim["min_resolvable_mm"], 0.5)
    # High contrast above the grid's Nyquist frequency is aliasing, not resolution.
    lim = resolution.resolved_limit(els, [0.9, 0.9, 0.9], ("bars_along_y",), {"bars_along_y": 1.15})
    assert (lim["group"], lim["element"]) == (0, 2)
