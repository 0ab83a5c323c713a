from .interiors import INTERIOR_EROSION_PX, MIN_INTERIOR_PX, interior_means, piece_means
from .loaders import LabeledCube, load_envi, load_labeled, read_image_cube
from .make import generate_scene, make_dataset, plan_dataset, read_labels, read_manifest
from .pieces import PieceSet, dataset_pieces, read_pieces, simulate_pieces, write_pieces
from .public import load_public
from .splits import sample_pixel_masks

__all__ = [
    "INTERIOR_EROSION_PX",
    "LabeledCube",
    "MIN_INTERIOR_PX",
    "PieceSet",
    "dataset_pieces",
    "generate_scene",
    "interior_means",
    "load_envi",
    "load_labeled",
    "load_public",
    "make_dataset",
    "piece_means",
    "plan_dataset",
    "read_image_cube",
    "read_labels",
    "read_manifest",
    "read_pieces",
    "sample_pixel_masks",
    "simulate_pieces",
    "write_pieces",
]
