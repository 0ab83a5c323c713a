from .calibration import calibrate_geometry, load_calibration
from .cubefile import Cube, export_envi, pseudo_rgb, read_cube, save_png, write_cube
from .dots import detect_dots, parse_target
from .geometry import WORKING_HEIGHT_MM, ExactModel, MetricGrid, PaperModel, PrismGeometry, default_grid
from .radiometry import calibrate_radiometry, calibration_from_scan
from .reconstruct import StreamingReconstructor, assemble_raw, reconstruct
from .scanfile import RawScan, read_scan, write_scan

__all__ = [
    "Cube",
    "ExactModel",
    "MetricGrid",
    "PaperModel",
    "PrismGeometry",
    "RawScan",
    "StreamingReconstructor",
    "WORKING_HEIGHT_MM",
    "assemble_raw",
    "calibrate_geometry",
    "calibrate_radiometry",
    "calibration_from_scan",
    "default_grid",
    "detect_dots",
    "export_envi",
    "load_calibration",
    "parse_target",
    "pseudo_rgb",
    "read_cube",
    "read_scan",
    "reconstruct",
    "save_png",
    "write_cube",
    "write_scan",
]
