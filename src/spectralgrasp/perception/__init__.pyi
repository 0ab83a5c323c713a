from .baselines import GaussianPixelClassifier
from .classify import load_classifier
from .decide import DecisionConfig, decide
from .modeldir import ModelDir
from .models import MODEL_NAMES, get_spec
from .objects import Grid, ObjectConfig, detect_objects
from .pipeline import Perception, PerceptionConfig, overlay, perceive
from .pixels import labelled_image_source, open_source
from .segment import SpectralSegmenter
from .suction import SuctionConfig
from .train import TrainConfig, train_model
from .types import DetectedObject, PickDecision, PixelProbabilities, SuctionCandidate

__all__ = [
    "DecisionConfig",
    "DetectedObject",
    "GaussianPixelClassifier",
    "Grid",
    "MODEL_NAMES",
    "ModelDir",
    "ObjectConfig",
    "Perception",
    "PerceptionConfig",
    "PickDecision",
    "PixelProbabilities",
    "SpectralSegmenter",
    "SuctionCandidate",
    "SuctionConfig",
    "TrainConfig",
    "decide",
    "detect_objects",
    "get_spec",
    "labelled_image_source",
    "load_classifier",
    "open_source",
    "overlay",
    "perceive",
    "train_model",
]
