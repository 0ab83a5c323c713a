from .materials import DYES, FIBRES
from .rgb_camera import RgbCameraConfig, halogen_spectrum, render_rgb
from .scenes import PAPER_FIBRES, PhysicalSample, SceneConfig, TextilePiece, TextileScene, make_samples, make_scene

__all__ = [
    "DYES",
    "FIBRES",
    "PAPER_FIBRES",
    "PhysicalSample",
    "RgbCameraConfig",
    "SceneConfig",
    "TextilePiece",
    "TextileScene",
    "halogen_spectrum",
    "make_samples",
    "make_scene",
    "render_rgb",
]
