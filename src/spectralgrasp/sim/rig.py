"""The simulated PRISM as it was *built*: the physical truth the simulator traces rays through.

`AsBuiltRig` holds the designer's nominal values (what goes into a scan file's geometry
attributes, `nominal_geometry`) plus the assembly errors a real rig has. The geometric calibration
must find those errors from a target scan; the simulator never tells the reconstruction about them
(it writes the nominal geometry into the file).

Frames (same as `cube.geometry`'s docstring): rig frame in mm, prism axis = x, z up, y horizontal
towards the camera. The camera's projection centre (entrance pupil) is nominally at
(0, camera_distance_mm, camera_axis_height_mm) and looks along -y with its slit along x.

Camera presets (`VNIR`, `SWIR`, `QUICK`) describe the sensor + spectrograph; the lens is chosen by
the rig for a design field of view (38 deg across the sensor's full width, docs/reference-data.md:
"38 deg standard lens (unverified)"), which with 512 px at the reference rig's 451.1 mm unfolded
nadir ray gives PrismGeometry's default nadir_pixel_mm = 0.6067 mm.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from spectralgrasp.cube.geometry import WORKING_HEIGHT_MM, PrismGeometry  # only to WRITE the nominal geometry
from spectralgrasp.errors import FieldError

_R_MM = 73.5  # prism circumradius (docs/reference-data.md, reference configuration)


@dataclass(frozen=True)
class CameraSpec:
    """A line-scan spectral camera: sensor, spectrograph and its radiometric constants.

    One "element" is one delivered (binned) pixel of one spectral row; the noise constants apply
    to it as delivered (assumed: binning by averaging inside the camera, so full well and read
    noise per delivered element are those of one native pixel).
    """

    name: str
    n_bands: int
    wavelength_min_nm: float
    wavelength_max_nm: float
    fwhm_nm: float  # spectral response function (Gaussian) full width at half maximum
    width_px: int  # delivered spatial pixels (after binning / ROI)
    pixel_pitch_um: float  # delivered pixel pitch along the slit, on the sensor
    full_width_px: int | None = None  # pixels the lens FOV is designed over (None: width_px; ROI cameras)
    slit_width_px: float = 1.0  # slit width imaged onto the sensor, in pixels (assumed: matched slit)
    bit_depth: int = 12
    full_well_e: float = 13_500.0
    read_noise_e: float = 13.0
    dark_current_e_s: float = 125.0
    black_level_dn: float = 64.0  # pedestal so that read noise around zero is not clipped (assumed)
    prnu_frac: float = 0.006  # photo-response non-uniformity, 1 sigma (docs/reference-data.md: < 1 %)
    dsnu_dn: float = 1.0  # dark-signal (offset) non-uniformity, 1 sigma (assumed)
    n_dead: int = 3  # dead (stuck at 0) sensor elements (assumed: "a few")
    n_hot: int = 1  # hot (stuck at saturation) sensor elements (assumed)
    qe_model: str = "si_cmos"  # "si_cmos" (CMV4000-class) or "ingaas"
    optics_transmission: float = 0.45  # lens x spectrograph (grating) throughput (assumed)
    image_rows: int = 871  # frames per facet sweep = rows of the reconstructed image (docs/reference-data.md: 871)
    # Operator's exposure: white reference at ~50-80 % of full scale. None: set automatically to put a
    # 99 % panel at 70 % of full well in the brightest band (sim.sensor.auto_exposure_s).
    default_exposure_s: float | None = 0.002
    unit_seed: int = 7  # this camera unit's fixed-pattern noise (same for every scan it makes)

    def __post_init__(self) -> None:
        if self.n_bands < 1 or self.width_px < 1:
            raise FieldError("CameraSpec", "n_bands/width_px", f"must be >= 1, got {self.n_bands}, {self.width_px}")
        if not (0 < self.wavelength_min_nm < self.wavelength_max_nm):
            raise FieldError("CameraSpec", "wavelength_min_nm", "need 0 < min < max")
        if self.qe_model not in ("si_cmos", "ingaas"):
            raise FieldError("CameraSpec", "qe_model", f"unknown {self.qe_model!r}", "use 'si_cmos' or 'ingaas'")
        if self.image_rows < 2:
            raise FieldError("CameraSpec", "image_rows", f"must be >= 2, got {self.image_rows}")

    @property
    def wavelength_nm(self) -> np.ndarray:
        """Band centres, one per spectral row (uniform dispersion)."""
        if self.n_bands == 1:
            return np.array([0.5 * (self.wavelength_min_nm + self.wavelength_max_nm)])
        return np.linspace(self.wavelength_min_nm, self.wavelength_max_nm, self.n_bands)

    @property
    def band_step_nm(self) -> float:
        if self.n_bands == 1:
            return self.wavelength_max_nm - self.wavelength_min_nm
        return (self.wavelength_max_nm - self.wavelength_min_nm) / (self.n_bands - 1)

    @property
    def saturation_dn(self) -> int:
        return 2**self.bit_depth - 1

    @property
    def gain_e_per_dn(self) -> float:
        """Full well maps onto the DN range above the black level."""
        return self.full_well_e / (self.saturation_dn - self.black_level_dn)

    @property
    def lens_width_px(self) -> int:
        return self.full_width_px or self.width_px


# Specim FX10 class (docs/reference-data.md, "Cameras"): 448 rows over 400-1000 nm (1.34 nm/row), 5.5 nm
# FWHM, 1024 px binned to 512 (pitch 2 x 5.5 um: CMV4000-class 5.5 um pixels, unverified for the FX10),
# 12 bit; noise constants of the CMV4000 datasheet (full well 13.5 ke-, read 13 e-, dark 125 e-/s).
VNIR = CameraSpec(
    name="VNIR (FX10 class)",
    n_bands=448,
    wavelength_min_nm=400.0,
    wavelength_max_nm=1000.0,
    fwhm_nm=5.5,
    width_px=512,
    pixel_pitch_um=11.0,
)

# Specim FX17 class: 224 rows over 900-1700 nm, 640 px, 8 nm FWHM (unverified). InGaAs constants are
# assumed (typical TE-cooled InGaAs line sensors): 15 um pitch, full well 200 ke-, read noise 150 e-,
# dark current 2e5 e-/s.
SWIR = CameraSpec(
    name="SWIR (FX17 class)",
    n_bands=224,
    wavelength_min_nm=900.0,
    wavelength_max_nm=1700.0,
    fwhm_nm=8.0,
    width_px=640,
    pixel_pitch_um=15.0,
    full_well_e=200_000.0,
    read_noise_e=150.0,
    dark_current_e_s=2.0e5,
    qe_model="ingaas",
    default_exposure_s=0.0015,
    unit_seed=17,
)

# For tests and quick runs: the VNIR sensor read out with summing binning, 8 columns x ~19 rows
# (448 -> 24 bands, FWHM = band step; 512 -> 64 px, same sensor width so the same 38 deg lens) and
# 120 frames per sweep. Summing n = 8 x 18.7 = 150 native elements: full well and light x n, read
# noise x sqrt(n), dark current x n; the slit stays one native pixel wide (1/8 of a binned pixel).
_N_BIN = 8 * 448 / 24
QUICK = CameraSpec(
    name="QUICK (binned test camera)",
    n_bands=24,
    wavelength_min_nm=400.0,
    wavelength_max_nm=1000.0,
    fwhm_nm=26.0,
    width_px=64,
    pixel_pitch_um=88.0,
    slit_width_px=0.125,
    image_rows=120,
    full_well_e=13_500.0 * _N_BIN,
    read_noise_e=13.0 * math.sqrt(_N_BIN),
    dark_current_e_s=125.0 * _N_BIN,
    n_dead=1,
    n_hot=1,
    default_exposure_s=0.002,
)


@dataclass(frozen=True)
class Lens:
    """Thin lens at the projection centre (entrance pupil).

    focal_length_mm None: chosen for the rig's design FOV over the camera's sensor width.
    focus_distance_mm None: focused at the as-built nadir distance (the operator focuses on the table).
    radial_k1: distortion on tan(field angle): tan_out = t (1 + k1 t^2), as in cube.geometry.
    blur_sigma_px: lens aberrations as a Gaussian in the image plane (assumed 0.3 px: a good
    machine-vision lens at full aperture); diffraction is added per wavelength in optics.
    """

    focal_length_mm: float | None = None
    f_number: float = 2.0  # assumed: fast C-mount lens, typical for push-broom cameras
    focus_distance_mm: float | None = None
    radial_k1: float = 0.0
    blur_sigma_px: float = 0.3


@dataclass(frozen=True)
class AsBuiltRig:
    """The physical rig: nominal design values + as-built errors (all errors default to zero)."""

    # --- design (nominal) ---
    facets: int = 10  # docs/reference-data.md
    circumradius_mm: float = _R_MM  # docs/reference-data.md
    facet_reflectivity: float = 0.95  # silvered facets, ~95 % (docs/reference-data.md)
    prism_length_mm: float = 120.0  # along x (assumed; the slit fan needs ~70 mm at the facets)
    camera_distance_mm: float = 150.0  # projection centre to prism axis, horizontal (PrismGeometry default)
    camera_axis_height_mm: float = -math.sqrt(2.0) / 2.0 * _R_MM  # docs/reference-data.md: -(sqrt 2 / 2) r
    working_height_mm: float = WORKING_HEIGHT_MM  # optical axis to table (the release's H)
    design_fov_deg: float = 38.0  # lens FOV across the sensor (docs/reference-data.md: 38 deg, unverified)
    camera: CameraSpec = VNIR
    lens: Lens = Lens()
    # --- as-built errors (what geometric calibration has to find) ---
    working_height_error_mm: float = 0.0  # table this much further below the camera than designed
    camera_height_error_mm: float = 0.0  # projection centre this much higher than designed
    camera_distance_error_mm: float = 0.0  # projection centre this much further from the prism axis
    encoder_zero_offset_rad: float = 0.0  # true theta = encoder reading + this (PrismGeometry convention)
    optical_center_error_px: float = 0.0  # principal point this many pixels towards +u
    focal_length_error_frac: float = 0.0  # true focal length = design x (1 + this)
    # Effects the ExactModel does not have:
    camera_pitch_rad: float = 0.0  # optical axis tilted up (rotation about x)
    camera_yaw_rad: float = 0.0  # optical axis turned towards +x (rotation about z)
    camera_roll_rad: float = 0.0  # slit rotated about the optical axis
    table_tilt_x_rad: float = 0.0  # table normal rotated about x (the table rises towards +y)
    table_tilt_y_rad: float = 0.0  # table normal rotated about y (the table rises towards -x)

    def __post_init__(self) -> None:
        if self.facets < 3:
            raise FieldError("AsBuiltRig", "facets", f"must be >= 3, got {self.facets}")
        for name in ("circumradius_mm", "camera_distance_mm", "working_height_mm", "design_fov_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise FieldError("AsBuiltRig", name, f"must be a positive finite number, got {v}")
        if not (0.0 < self.facet_reflectivity <= 1.0):
            raise FieldError("AsBuiltRig", "facet_reflectivity", f"must be in (0, 1], got {self.facet_reflectivity}")

    # --- derived: design values ---
    @property
    def apothem_mm(self) -> float:
        return self.circumradius_mm * math.cos(math.pi / self.facets)

    @property
    def design_focal_length_mm(self) -> float:
        """Focal length giving the design FOV across the camera's full sensor width."""
        if self.lens.focal_length_mm is not None:
            return self.lens.focal_length_mm
        w_mm = self.camera.lens_width_px * self.camera.pixel_pitch_um * 1e-3
        return 0.5 * w_mm / math.tan(math.radians(self.design_fov_deg) / 2.0)

    # --- derived: as-built values ---
    @property
    def focal_length_mm(self) -> float:
        return self.design_focal_length_mm * (1.0 + self.focal_length_error_frac)

    @property
    def pixel_pitch_mm(self) -> float:
        return self.camera.pixel_pitch_um * 1e-3

    @property
    def optical_center_px(self) -> float:
        """True principal point (column) of the delivered line."""
        return 0.5 * (self.camera.width_px - 1) + self.optical_center_error_px

    @property
    def camera_center_mm(self) -> np.ndarray:
        return np.array(
            [
                0.0,
                self.camera_distance_mm + self.camera_distance_error_mm,
                self.camera_axis_height_mm + self.camera_height_error_mm,
            ]
        )

    @property
    def table_height_z_mm(self) -> float:
        """Rig-frame z of the table plane below the prism axis (x = 0, y = 0)."""
        return self.camera_axis_height_mm - (self.working_height_mm + self.working_height_error_mm)

    def camera_rotation(self) -> np.ndarray:
        """3x3 matrix whose columns are the camera's axes in the rig frame.

        Columns: e_x along the slit (nominally +x), e_y across the slit (nominally +z, up),
        e_z the optical axis (nominally -y). Errors: roll about the optical axis first, then
        pitch about rig x, then yaw about rig z.
        """
        base = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # columns e_x, e_y, e_z
        cr, sr = math.cos(self.camera_roll_rad), math.sin(self.camera_roll_rad)
        roll = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])  # in camera coordinates
        cp, sp = math.cos(self.camera_pitch_rad), math.sin(self.camera_pitch_rad)
        # Positive pitch lifts the axis (-y) towards +z: rotation about +x by -pitch.
        pitch = np.array([[1.0, 0.0, 0.0], [0.0, cp, sp], [0.0, -sp, cp]])
        cy, sy = math.cos(self.camera_yaw_rad), math.sin(self.camera_yaw_rad)
        # Positive yaw turns the axis (-y) towards +x: rotation about +z by +yaw.
        yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        return yaw @ pitch @ base @ roll

    def table_normal(self) -> np.ndarray:
        tx, ty = self.table_tilt_x_rad, self.table_tilt_y_rad
        n = np.array([math.sin(ty), -math.sin(tx) * math.cos(ty), math.cos(tx) * math.cos(ty)])
        return n / np.linalg.norm(n)

    # --- variants ---
    def at_working_height(self, working_height_mm: float) -> "AsBuiltRig":
        """The same rig with the table moved (errors kept; lens refocused if focus is automatic)."""
        return dataclasses.replace(self, working_height_mm=float(working_height_mm))

    def with_camera(self, camera: CameraSpec) -> "AsBuiltRig":
        return dataclasses.replace(self, camera=camera)

    def perfect(self) -> "AsBuiltRig":
        """This rig with every as-built error set to zero (the designer's rig)."""
        zero = {f: 0.0 for f in _ERROR_FIELDS}
        return dataclasses.replace(self, **zero)

    def truth_dict(self) -> dict:
        """The as-built parameters, for evaluating a calibration (a calibration must not read this)."""
        d = {f: getattr(self, f) for f in _ERROR_FIELDS}
        d.update(
            focal_length_mm=self.focal_length_mm,
            optical_center_px=self.optical_center_px,
            radial_k1=self.lens.radial_k1,
            f_number=self.lens.f_number,
            working_height_true_mm=self.working_height_mm + self.working_height_error_mm,
            camera_axis_height_true_mm=self.camera_axis_height_mm + self.camera_height_error_mm,
            camera_distance_true_mm=self.camera_distance_mm + self.camera_distance_error_mm,
        )
        return d


_ERROR_FIELDS = (
    "working_height_error_mm",
    "camera_height_error_mm",
    "camera_distance_error_mm",
    "encoder_zero_offset_rad",
    "optical_center_error_px",
    "focal_length_error_frac",
    "camera_pitch_rad",
    "camera_yaw_rad",
    "camera_roll_rad",
    "table_tilt_x_rad",
    "table_tilt_y_rad",
)


# Default assembly errors of `as_built()`. All assumed (no rig measurements exist): magnitudes a careful
# workshop assembly reaches with ordinary parts, chosen inside the ranges the task set for calibration.
DEFAULT_ERRORS = {
    "working_height_error_mm": 1.5,  # table spacer / bracket tolerance (1-2 mm)
    "camera_height_error_mm": 0.3,  # camera mount (0.3 mm)
    "camera_distance_error_mm": -0.4,  # camera slide position
    "encoder_zero_offset_rad": math.radians(0.12),  # facet phase vs encoder index (0.05-0.2 deg)
    "optical_center_error_px": 1.4,  # sensor not centred on the lens axis (1-2 px)
    "focal_length_error_frac": 0.005,  # focal length tolerance (0.5 %)
    "camera_pitch_rad": math.radians(0.1),  # not in the ExactModel
    "camera_yaw_rad": math.radians(0.05),  # not in the ExactModel
    "camera_roll_rad": math.radians(0.05),  # not in the ExactModel
    "table_tilt_x_rad": math.radians(0.1),  # not in the ExactModel
    "table_tilt_y_rad": math.radians(0.05),  # not in the ExactModel
}
# Barrel distortion of the as-built lens (assumed: ~ -1 % at the 19 deg field edge, typical of an
# 8 mm C-mount lens). The designer writes radial_k1 = 0.
DEFAULT_RADIAL_K1 = -0.08


def as_built(
    seed: int | None = None, camera: CameraSpec = VNIR, working_height_mm: float = WORKING_HEIGHT_MM
) -> AsBuiltRig:
    """The default as-built rig.

    seed None: the documented fixed errors `DEFAULT_ERRORS`. With a seed: each error drawn
    uniformly with random sign at 50-150 % of its default magnitude (a different unit of the same
    build quality), and k1 at 50-150 % of DEFAULT_RADIAL_K1.
    """
    errors = dict(DEFAULT_ERRORS)
    k1 = DEFAULT_RADIAL_K1
    if seed is not None:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x716]))
        for k in errors:
            errors[k] = float(errors[k] * rng.uniform(0.5, 1.5) * rng.choice([-1.0, 1.0]))
        k1 = float(k1 * rng.uniform(0.5, 1.5))
    return AsBuiltRig(camera=camera, working_height_mm=float(working_height_mm), lens=Lens(radial_k1=k1), **errors)


def nominal_geometry(rig: AsBuiltRig) -> PrismGeometry:
    """What the designer writes down: nominal values only, none of the as-built errors.

    nadir_pixel_mm = (unfolded nominal nadir ray length) x pitch / design focal length, where the
    nominal nadir ray runs horizontally from the lens to the facet (reflection point at
    y_m = (a - z_A sin(-pi/4)) / cos(-pi/4)) and then straight down to the table.
    """
    psi = -math.pi / 4.0
    y_m = (rig.apothem_mm - rig.camera_axis_height_mm * math.sin(psi)) / math.cos(psi)
    l0 = rig.camera_distance_mm - y_m + rig.working_height_mm
    dx = l0 * rig.pixel_pitch_mm / rig.design_focal_length_mm
    cam = rig.camera
    return PrismGeometry(
        facets=rig.facets,
        circumradius_mm=rig.circumradius_mm,
        camera_axis_height_mm=rig.camera_axis_height_mm,
        camera_distance_mm=rig.camera_distance_mm,
        working_height_mm=rig.working_height_mm,
        nadir_pixel_mm=dx,
        width_px=cam.width_px,
        optical_center_px=0.5 * (cam.width_px - 1),
        rows=cam.image_rows,
        theta_offset_rad=0.0,
        radial_k1=0.0,
    )
