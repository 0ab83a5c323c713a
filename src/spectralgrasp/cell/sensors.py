"""What the loop sees through: the simulated PRISM (hyperspectral) or an RGB camera, and perception.

Scanners turn the scene as it lies now into what perception reads, and say how long that took in
simulated time:

* `HsiScanner`: devices.sim_prism.simulate_scan (the as-built rig, darks and white recorded once and
  reused for every later scan of the session, as a cell does) -> cube.reconstruct. Sweep time from the
  simulated rig's clock.
* `RgbScanner`: the same scene rendered by world.rgb_camera (CIE 1931 observer, halogen light, sensor
  noise) on the cube's metric grid, wrapped as a cube-like image with 3 "bands"; it is the RGB
  baseline's view (an RGB camera beside the PRISM, registered to the table frame). Exposure time
  `frame_time_s`.

`PerceptionPerceiver` wraps perception.pipeline.perceive (segment -> classify -> objects -> suction
-> decide) for the loop; if the decider's pick falls where the loop has used up its retries, the
decider picks again among the same objects under the cell's rules (perception.decide.cell_rules).

`last_resort` (on by default; `experiment sorting --no-last-resort` turns it off): when the decider
finds nothing pickable but labelled pieces are left, the loop would stop and leave them. Instead it
tries the best of them:
first a piece taken to lie under another but with a suction point clear of it (its point already
keeps `cover_margin_mm` from the piece on top), then a piece too small for the whole cup, at its point
of largest clearance if that is at least `last_resort_clearance_frac` of the cup radius (the ground
truth cell, cell.oracle, picks such partial footprints too). The physics decides what the cup takes:
a miss is retried and then left by the loop's rules, a second piece carried along is a double pick.
Nothing here is worse than stopping: every piece it tries would otherwise stay on the table.
Measured (52 x 5 black pieces, docs/cell.md): cluttered heaps 98.1 % with it, 77.3 % without;
discrete 100 % with it, 99.2 % without (two glossy silk pieces the segmenter cut into
fragments too small for the whole cup).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from spectralgrasp.cell.layout import FIELD_OF_VIEW_MM
from spectralgrasp.cell.oracle import fibre_of
from spectralgrasp.devices.cup import CUP_DIAMETER_MM
from spectralgrasp.errors import FieldError
from spectralgrasp.perception.decide import cell_rules, decide
from spectralgrasp.perception.pipeline import Perception, PerceptionConfig, perceive
from spectralgrasp.perception.segment import Segmenter
from spectralgrasp.perception.suction import SuctionConfig, best_point, cover_window
from spectralgrasp.perception.types import DetectedObject, PickDecision, PixelClassifier


def binned_vnir():
    """The VNIR camera with 8 spectral rows binned into one (56 bands, ~11 nm): the same optics and
    spatial sampling, ~8 x less to render. Binning sums 8 rows, so full well, read noise (in
    quadrature) and dark current scale with 8 (as the QUICK preset does with its own binning)."""
    import dataclasses
    import math

    from spectralgrasp.sim.rig import VNIR

    n = 8
    return dataclasses.replace(
        VNIR,
        name=f"VNIR binned x{n} ({VNIR.n_bands // n} bands)",
        n_bands=VNIR.n_bands // n,
        fwhm_nm=11.0,
        full_well_e=VNIR.full_well_e * n,
        read_noise_e=VNIR.read_noise_e * math.sqrt(n),
        dark_current_e_s=VNIR.dark_current_e_s * n,
    )


@dataclass
class HsiScanner:
    seed: int = 0
    quick: bool = False
    bands: slice | None = None
    camera: Any = None
    _refs: Any = field(default=None, repr=False)
    n_scans: int = 0

    def __call__(self, scene) -> tuple[Any, float]:
        from spectralgrasp.cube.reconstruct import reconstruct
        from spectralgrasp.devices.sim_prism import scan_references, simulate_scan

        raw = simulate_scan(scene, seed=self.seed, quick=self.quick, camera=self.camera, references=self._refs)
        if self._refs is None:
            self._refs = scan_references(raw)
        self.n_scans += 1
        sweep_s = float(raw.metadata.get("sim_time_s", 0.0))  # the first scan includes darks and the white sweep
        return reconstruct(raw, bands=self.bands), sweep_s


@dataclass(frozen=True)
class RgbImage:
    """A registered RGB picture, shaped like a cube (reflectance (H, W, 3) in [0, 1])."""

    reflectance: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    wavelength_nm: np.ndarray
    valid: np.ndarray
    attrs: dict = field(default_factory=dict)

    masks: dict = field(default_factory=dict)

    @property
    def shape(self):
        return self.reflectance.shape

    @property
    def pixel_mm(self) -> tuple[float, float]:
        """(dy, dx) grid spacing in mm, as Cube.pixel_mm."""
        return (float(self.y_mm[1] - self.y_mm[0]), float(self.x_mm[1] - self.x_mm[0]))


def rgb_grid(pixel_mm: float = 0.6, fov_mm: tuple[float, float, float, float] = FIELD_OF_VIEW_MM):
    x0, x1, y0, y1 = fov_mm
    return np.arange(x0, x1, pixel_mm) + pixel_mm / 2, np.arange(y0, y1, pixel_mm) + pixel_mm / 2


@dataclass
class RgbScanner:
    seed: int = 0
    pixel_mm: float = 0.6  # the cube's nadir pixel (sim.rig: 0.6067 mm)
    frame_time_s: float = 0.05  # one exposure + readout of a machine-vision RGB camera (assumed)
    temperature_k: float = 3000.0  # the cell's halogen lamps
    n_scans: int = 0

    def __call__(self, scene) -> tuple[RgbImage, float]:
        from spectralgrasp.world.rgb_camera import halogen_spectrum, render_rgb

        x, y = rgb_grid(self.pixel_mm)
        wl = np.arange(380.0, 781.0, 10.0)
        xx, yy = np.meshgrid(x, y)
        refl = scene.reflectance_at(xx.ravel(), yy.ravel(), wl).reshape(y.size, x.size, wl.size)
        rng = np.random.default_rng([self.seed, self.n_scans])
        img = render_rgb(refl, wl, halogen_spectrum(wl, self.temperature_k), rng).astype(np.float32) / 255.0
        self.n_scans += 1
        return RgbImage(img, x, y, np.array([610.0, 550.0, 465.0]), np.ones(img.shape[:2], bool)), self.frame_time_s


@dataclass
class PerceptionPerceiver:
    """The real scene understanding (perception.pipeline.perceive) as the loop's perceiver."""

    classifier: PixelClassifier
    bins: dict[str, str]  # fibre -> bin
    cup_radius_mm: float = CUP_DIAMETER_MM / 2  # the cell's cup (SimCell.cup_params.radius_mm)
    segmenter: Segmenter | None = None  # None: perception's default (the spectral segmenter)
    config: PerceptionConfig | None = None  # None: perception's defaults, for this cup
    name: str = "perception"
    last: Perception | None = None  # the last Perception (for the report)
    timings_s: dict[str, float] = field(default_factory=dict)
    last_resort: bool = True  # module docstring
    last_resort_clearance_frac: float = 0.6  # as the cell's rules' partial footprints (perception.decide.cell_rules)

    def __post_init__(self) -> None:
        # one cup: perception places suction points for the cup the cell carries
        d = 2 * self.cup_radius_mm
        if self.config is None:
            self.config = PerceptionConfig(suction=SuctionConfig(cup_diameter_mm=d))
        elif self.config.suction.cup_diameter_mm != d:
            raise FieldError(
                "PerceptionPerceiver",
                "config.suction.cup_diameter_mm",
                f"{self.config.suction.cup_diameter_mm:g} mm, but the cell's cup is {d:g} mm across",
                "leave config.suction out, or give it the cell's cup (cell.cup_params.diameter_mm)",
            )

    def __call__(self, cube, excluded_xy_mm: Sequence[tuple[float, float]] = ()):
        assert self.config is not None  # set for the cell's cup in __post_init__
        t = time.perf_counter()
        p = perceive(cube, self.classifier, self.segmenter, self.config)
        self.timings_s["perceive_s"] = self.timings_s.get("perceive_s", 0.0) + time.perf_counter() - t
        self.last = p
        objects = list(p.objects)
        d = p.decision
        clash = d.suction_xy_mm is not None and any(
            (d.suction_xy_mm[0] - x) ** 2 + (d.suction_xy_mm[1] - y) ** 2 < self.cup_radius_mm**2
            for x, y in excluded_xy_mm
        )
        if not clash:
            if d.object_id is None:
                if self.last_resort and objects:
                    alt = self._last_resort(p, excluded_xy_mm)
                    if alt is not None:
                        return objects, alt
                return objects, d
            fib = fibre_of(d.label)
            if fib in self.bins:  # the cell's bins are named by fibre
                return objects, replace(d, bin_name=self.bins[fib])
        rules = cell_rules(self.bins)
        return objects, decide(objects, rules, cup_radius_mm=self.cup_radius_mm, excluded_xy_mm=excluded_xy_mm)

    def _last_resort(self, p: Perception, excluded_xy_mm: Sequence[tuple[float, float]]) -> PickDecision | None:
        """The best pick among labelled pieces the decider left, or None (module docstring)."""
        need = self.last_resort_clearance_frac * self.cup_radius_mm
        tries: list[tuple[int, float, DetectedObject, tuple[float, float], str, str]] = []
        for o in p.objects:
            fib = fibre_of(o.label)
            if fib is None or fib not in self.bins:
                continue
            if o.suction:  # the whole cup fits, clear of the piece(s) on top
                xy, cl, kind = o.suction[0].xy_mm, o.suction[0].clearance_mm, "under another piece, cup clear of it"
                rank = 0
            else:
                point = best_point(o, p.grid, cover=cover_window(p.labels, o.covered_by))
                if point is None or point[1] < need:
                    continue
                (xy, cl), kind, rank = point, "partial footprint", 1
            if any((xy[0] - x) ** 2 + (xy[1] - y) ** 2 < self.cup_radius_mm**2 for x, y in excluded_xy_mm):
                continue
            tries.append((rank, -cl, o, xy, kind, self.bins[fib]))
        if not tries:
            return None
        rank, neg_cl, o, xy, kind, bin_name = min(tries, key=lambda t: (t[0], t[1], t[2].object_id))
        return PickDecision(
            o.object_id,
            o.label,
            bin_name,
            xy,
            f"last resort ({kind}), clearance {-neg_cl:.1f} mm",
            p.decision.skipped,
        )
