"""The pixel classifiers, one module per model, and the registry that names them.

Every model takes MNF features (`perception/mnf.py`, the same fitted transform for all models, so
the comparison is of the networks, not of the preprocessing) and returns class logits:

  input "spectrum": (N, k)        one pixel's k MNF components
  input "patch":    (N, k, p, p)  the k components of the p x p neighbourhood centred on the pixel

Optional hooks the training loop uses when a model defines them:
  `pretrain_loss(x)`  unsupervised loss for a pre-training phase on unlabelled pixels (Mei 2019)
  `aux_loss(x)`       unsupervised loss added to every step on unlabelled pixels (Boulch 2017)

Each model was written from its paper (no code of DeepHyperX or the paper's release); where the
paper's sizes do not fit k MNF components, the module says what was changed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from spectralgrasp.errors import FieldError


@dataclass(frozen=True)
class ModelSpec:
    name: str
    input: str  # "spectrum" or "patch"
    patch_px: int  # 1 for spectrum models
    source: str  # the paper
    build: Callable[..., object]  # build(n_features, n_classes) -> torch.nn.Module
    summary: str
    # inference_module(trained model, n_features) -> an equivalent module that runs faster (exported
    # to ONNX and used by the torch runtime); None: the model itself
    inference: Callable[..., object] | None = None

    def for_inference(self, model, n_features: int):
        return self.inference(model, n_features) if self.inference else model.eval()


def _specs() -> dict[str, ModelSpec]:
    from spectralgrasp.perception.models import boulch2017, hu2015, li2017, mei2019, ours

    return {m.SPEC.name: m.SPEC for m in (ours, hu2015, li2017, mei2019, boulch2017)}


MODEL_NAMES = ("ours", "hu2015", "li2017", "mei2019", "boulch2017")
MIN_FEATURES = 4  # two halvings by pooling (ours, Boulch, Mei) leave one sample


def get_spec(name: str) -> ModelSpec:
    specs = _specs()
    if name not in specs:
        raise FieldError("models", "model", f"unknown model {name!r}", f"choose one of {list(MODEL_NAMES)}")
    return specs[name]


def build_model(name: str, n_features: int, n_classes: int, seed: int = 0):
    """The model `name`, its weights initialised from `seed` (same seed -> same weights)."""
    import torch

    spec = get_spec(name)
    if n_features < MIN_FEATURES:
        raise FieldError(
            "models",
            "n_components",
            f"{name} needs at least {MIN_FEATURES} input features, got {n_features}",
            f"keep at least {MIN_FEATURES} MNF components (--components)",
        )
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return spec.build(n_features, n_classes)


__all__ = ["ModelSpec", "MODEL_NAMES", "get_spec", "build_model"]
