"""Training: a PixelSource -> MNF fitted on the training pixels -> a trained network -> a model dir.

The steps are separate functions so that a distributed run (torchrun DDP) reuses them as they are:

1. `fit_source_mnf`  streams the training images once in row blocks and accumulates the signal
   and neighbour-difference statistics (float64 sums; memory O(bands^2), not O(pixels)).
2. `gather_pool`     streams each split's images again, applies the MNF and keeps a seeded,
   per-class capped draw of pixels (features, or patches of features for patch models) plus a
   capped draw of unlabelled pixels for the unsupervised losses. The cap bounds memory whatever
   the dataset's size (10 full-size scenes, ~8 GB of cubes, fit in a few hundred MB).
3. `build_model` / `make_optimizer` construct the network and its optimiser from the seed.
4. `BalancedSampler` draws class-balanced batches (every class equally often, with replacement),
   seeded per epoch, and splits each epoch's indices over `world_size` ranks.
5. `fit`             pre-training (models with `pretrain_loss`), then supervised epochs with early
   stopping on the validation split's average accuracy; keeps the best epoch's weights.
6. `evaluate`        classifies every labelled test pixel (whole images, streamed) -> OA, AA, kappa.
7. `train_model`     runs 1-6; only rank 0 writes the model dir (`modeldir.write_model_dir`).

Same seed, same data, same thread count -> the same weights (a test checks it).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.classify import mnf_features, patches_at, predict_features
from spectralgrasp.perception.mnf import (
    CovarianceAccumulator,
    MNFTransform,
    fit_mnf,
    neighbour_differences,
    standardised_bands,
)
from spectralgrasp.perception.pixels import UNLABELLED, UNUSED, LabelledImage, PixelSource

LR_SCHEDULES = ("constant", "cosine")
FEATURES = ("mnf", "bands")
SELECT_ON = ("aa", "oa", "nll")


@dataclass(frozen=True)
class TrainConfig:
    model: str = "ours"
    seed: int = 0
    epochs: int = 40
    patience: int = 6  # epochs without a better validation AA before stopping
    batch_size: int = 256
    steps_per_epoch: int = 200
    lr: float = 2e-3  # Adam
    weight_decay: float = 1e-4
    pretrain_epochs: int = 5  # models with pretrain_loss only
    max_train_per_class: int = 20000
    max_validation_per_class: int = 4000
    max_unlabelled: int = 20000
    n_components: int | float | None = None  # MNF rule of perception/mnf.py when None
    # > 0: validate and keep an exponential moving average of the weights (and BatchNorm statistics),
    # updated after every step with this decay, instead of the last step's weights (off by default;
    # studies/ours_recipe_study.py measures it)
    ema_decay: float = 0.0
    block_rows: int = 32
    # Early stopping cannot end training before this many supervised optimiser steps: on a small
    # training set the first validations are noise, and patience alone stopped runs at their first
    # evaluation (docs/perception-classifiers.md, "Real data").
    min_steps: int = 2000
    # "constant" (the rate `lr` throughout) or "cosine" (from `lr` down to lr / 100 over the
    # epochs * steps_per_epoch planned steps; early stopping may end it sooner)
    lr_schedule: str = "constant"
    # what the networks see: "mnf" (the MNF components, perception/mnf.py) or "bands" (every band,
    # standardised: the input of the published baselines' own papers)
    features: str = "mnf"
    # what early stopping keeps the best of, on the validation pixels: "aa" (average accuracy),
    # "oa" (overall accuracy) or "nll" (class-balanced negative log-likelihood, smooth where a class
    # has one or two validation pixels and its accuracy can only be 0 or 1)
    select_on: str = "aa"

    def __post_init__(self) -> None:
        if self.select_on not in SELECT_ON:
            raise FieldError(
                "train", "select_on", f"unknown score {self.select_on!r}", f"choose one of {list(SELECT_ON)}"
            )
        if self.lr_schedule not in LR_SCHEDULES:
            raise FieldError(
                "train", "lr_schedule", f"unknown schedule {self.lr_schedule!r}", f"choose one of {list(LR_SCHEDULES)}"
            )
        if self.features not in FEATURES:
            raise FieldError(
                "train", "features", f"unknown features {self.features!r}", f"choose one of {list(FEATURES)}"
            )
        for name in ("epochs", "steps_per_epoch", "batch_size", "patience"):
            if int(getattr(self, name)) < 1:
                raise FieldError(
                    "train", name, f"must be at least 1, got {getattr(self, name)}", "give a positive count"
                )
        if self.min_steps < 0:
            raise FieldError("train", "min_steps", f"must be >= 0, got {self.min_steps}", "give 0 for no floor")

    @classmethod
    def quick(cls, **kw) -> "TrainConfig":
        base = dict(
            epochs=6,
            patience=3,
            steps_per_epoch=40,
            pretrain_epochs=2,
            max_train_per_class=2000,
            max_validation_per_class=500,
            max_unlabelled=2000,
            min_steps=0,
        )
        base.update(kw)
        return cls(**base)


@dataclass
class PixelPool:
    x: np.ndarray  # float32 (N, k) or (N, k, p, p)
    y: np.ndarray  # int64 (N,), UNLABELLED for unlabelled pixels

    def __len__(self) -> int:
        return int(self.y.size)


@dataclass
class FitResult:
    state: dict[str, Any]
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = -1
    best_val_aa: float = float("nan")
    train_s: float = 0.0
    steps: int = 0  # supervised optimiser steps taken
    best_step: int = 0  # steps taken when the kept weights were validated


# --- 1. MNF over the training images ------------------------------------------------------------

# Fewer same-class neighbour pairs than this many per band leave the noise covariance (bands x bands)
# poorly estimated, or singular: a sparse random draw of training pixels (10 % of a benchmark scene)
# has almost no horizontally adjacent pair, and MNF then ranks the directions the few pairs missed as
# noise-free, i.e. keeps noise (docs/perception-classifiers.md, "Real data").
MIN_NOISE_PAIRS_PER_BAND = 10


def fit_source_mnf(source: PixelSource, cfg: TrainConfig) -> MNFTransform:
    """MNF on the training images: signal statistics from the labelled training pixels; noise from
    neighbour differences of same-class labelled pixels, and, where those are too few
    (`MIN_NOISE_PAIRS_PER_BAND`), also of pairs of unlabelled pixels of the training images (no
    label is needed to difference two neighbours; a pair across a material edge adds a little signal
    to the noise estimate, which lowers that direction's SNR rather than inventing one).

    With `cfg.features == "bands"` no MNF is fitted: every band is standardised instead
    (`standardised_bands`), for models run on the bands as their papers did."""
    b = source.n_bands
    sig, noi = CovarianceAccumulator(b), CovarianceAccumulator(b, centred=False)
    unl = CovarianceAccumulator(b, centred=False)
    for im in source.images["train"]:
        for _, x, t in im.blocks(cfg.block_rows):
            lab = t >= 0
            s = x[lab]
            sig.add(s[np.all(np.isfinite(s), axis=1)])
            noi.add(neighbour_differences(x, np.where(lab, t, -1)))
            if cfg.features == "mnf" and noi.count < MIN_NOISE_PAIRS_PER_BAND * b:
                unl.add(neighbour_differences(x, np.where(t == UNLABELLED, 0, -1)))
    wl = source.wavelength_nm if source.wavelength_nm is not None else np.arange(b, dtype=np.float64)
    if cfg.features == "bands":
        return standardised_bands(sig, wl)
    if noi.count < MIN_NOISE_PAIRS_PER_BAND * b and unl.count:
        noi = noi.merged(unl)
    return fit_mnf(sig, noi, wl, n_components=cfg.n_components)


# --- 2. pools of MNF features -------------------------------------------------------------------


def _draw(counts: list[np.ndarray], cap: int, rng: np.random.Generator) -> list[list[np.ndarray]]:
    """For every class, `min(cap, total)` pixel ranks drawn without replacement over all images;
    returned per image and class as sorted ranks within that image's pixels of the class."""
    n_img, n_cls = len(counts), counts[0].size if counts else 0
    out = [[np.zeros(0, np.int64) for _ in range(n_cls)] for _ in range(n_img)]
    for c in range(n_cls):
        per = np.array([cnt[c] for cnt in counts], np.int64)
        total = int(per.sum())
        if total == 0:
            continue
        pick = np.sort(rng.choice(total, size=min(cap, total), replace=False))
        starts = np.concatenate([[0], np.cumsum(per)])
        for i in range(n_img):
            sel = pick[(pick >= starts[i]) & (pick < starts[i + 1])] - starts[i]
            out[i][c] = sel
    return out


def image_features(im: LabelledImage, mnf: MNFTransform, rows: int) -> np.ndarray:
    """(H, W, k) MNF features of the image's usable pixels (its `context`, else those with a target;
    0 elsewhere), streamed by row blocks. Patches are cut from this."""
    h, w, _ = im.shape
    out = np.zeros((h, w, mnf.n_components), np.float32)
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        usable = im.context[r0:r1] if im.context is not None else im.targets[r0:r1] != UNUSED
        if not usable.any():
            continue
        x = im.read_rows(r0, r1)
        out[r0:r1] = mnf_features(x, usable & np.all(np.isfinite(x), axis=2), mnf, rows)
    return out


def _add_pieces(pieces: list | None, im: LabelledImage, feats: np.ndarray) -> None:
    """Append the image's piece means (perception/object_model.py) to `pieces`, if collecting."""
    if pieces is not None and im.instances is not None:
        from spectralgrasp.datasets.interiors import piece_means

        pieces.append(piece_means(feats, im.instances, im.targets))


def gather_pool(
    images: list[LabelledImage],
    n_classes: int,
    mnf: MNFTransform,
    cap_per_class: int,
    cap_unlabelled: int,
    seed: int,
    input_kind: str,
    patch_px: int = 1,
    rows: int = 32,
    pieces: list | None = None,
) -> tuple[PixelPool, PixelPool]:
    """(labelled pool, unlabelled pool) of seeded per-class capped draws from `images`. `pieces`,
    if given, receives each image's piece means while its features are at hand (no second pass)."""
    rng = np.random.default_rng(seed)
    counts = [np.bincount(im.targets[im.targets >= 0].astype(np.int64), minlength=n_classes) for im in images]
    draws = _draw(counts, cap_per_class, rng)
    n_unl = [np.array([np.sum(im.targets == UNLABELLED)]) for im in images]
    draws_u = _draw(n_unl, cap_unlabelled, rng)
    xs, ys, xu = [], [], []
    for i, im in enumerate(images):
        feats = image_features(im, mnf, rows)
        _add_pieces(pieces, im, feats)
        flat_t = im.targets.ravel()
        width = im.shape[1]
        flat_f = feats.reshape(-1, feats.shape[2])

        def take(
            idx: np.ndarray, feats: np.ndarray = feats, flat_f: np.ndarray = flat_f, width: int = width
        ) -> np.ndarray:
            if input_kind == "spectrum":
                return flat_f[idx]
            return patches_at(feats, idx // width, idx % width, patch_px)

        for c in range(n_classes):
            idx = np.flatnonzero(flat_t == c)[draws[i][c]]
            if idx.size:
                xs.append(take(idx))
                ys.append(np.full(idx.size, c, np.int64))
        idx = np.flatnonzero(flat_t == UNLABELLED)[draws_u[i][0]]
        if idx.size:
            xu.append(take(idx))
        del feats
    shape = (mnf.n_components,) if input_kind == "spectrum" else (mnf.n_components, patch_px, patch_px)
    cat = lambda parts: np.concatenate(parts).astype(np.float32) if parts else np.zeros((0,) + shape, np.float32)  # noqa: E731
    lab = PixelPool(cat(xs), np.concatenate(ys) if ys else np.zeros(0, np.int64))
    unl = PixelPool(cat(xu), np.full(sum(len(a) for a in xu), UNLABELLED, np.int64))
    return lab, unl


# --- 3-4. model, optimiser, sampler ---------------------------------------------------------------


def make_optimizer(model, cfg: TrainConfig):
    import torch

    return torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


@dataclass(frozen=True)
class BalancedSampler:
    """Class-balanced batches: each batch position picks a class uniformly (from a shuffled equal
    tiling), then a pixel of that class uniformly, with replacement. Seeded by (seed, epoch); a
    distributed run gives every rank the slice [rank::world_size] of the same epoch's indices."""

    y: np.ndarray
    batch_size: int
    steps: int
    seed: int
    rank: int = 0
    world_size: int = 1

    def epoch(self, epoch: int) -> list[np.ndarray]:
        rng = np.random.default_rng([self.seed, epoch, 7])
        classes = np.unique(self.y)
        by_class = [np.flatnonzero(self.y == c) for c in classes]
        n = self.steps * self.batch_size * self.world_size
        pick_class = rng.permutation(np.resize(np.arange(classes.size), n))
        idx = np.empty(n, np.int64)
        for k, members in enumerate(by_class):
            sel = pick_class == k
            idx[sel] = members[rng.integers(0, members.size, size=int(sel.sum()))]
        idx = idx[self.rank :: self.world_size]
        return [idx[i : i + self.batch_size] for i in range(0, idx.size, self.batch_size)]


# --- 5. the loop ---------------------------------------------------------------------------------


def _accuracy_stats(confusion: np.ndarray) -> dict[str, float]:
    n = confusion.sum()
    if n == 0:
        return {"oa": float("nan"), "aa": float("nan"), "kappa": float("nan"), "oa_ci95": [float("nan")] * 2, "n": 0}
    oa = float(np.trace(confusion) / n)
    rows = confusion.sum(axis=1)
    per = np.diag(confusion)[rows > 0] / rows[rows > 0]
    pe = float(np.sum(rows * confusion.sum(axis=0)) / n**2)
    kappa = (oa - pe) / (1 - pe) if pe < 1 else float("nan")
    # Wilson interval over pixels: it treats pixels as independent, which neighbouring pixels of one
    # sample are not, so it is narrower than the sample-to-sample spread.
    z = 1.959964
    centre = (oa + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(oa * (1 - oa) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return {
        "oa": oa,
        "aa": float(per.mean()),
        "kappa": float(kappa),
        "oa_ci95": [centre - half, centre + half],
        "n": int(n),
        "per_class_accuracy": [float(v) for v in np.diag(confusion) / np.maximum(rows, 1)],
    }


def _predict_pool(model, x: np.ndarray, batch: int = 8192) -> np.ndarray:
    """float32 (N, C) log-probabilities of the pool's pixels."""
    import torch

    model.eval()
    out = []
    with torch.inference_mode():
        for s in range(0, len(x), batch):
            out.append(torch.log_softmax(model(torch.from_numpy(x[s : s + batch])), 1).numpy())
    return np.concatenate(out) if out else np.zeros((0, 0), np.float32)


def _balanced_nll(logp: np.ndarray, y: np.ndarray) -> float:
    """Mean over classes of the mean negative log-likelihood of the class's pixels: a smooth score
    that weights every class alike, as AA does."""
    per = [float(-logp[y == c, c].mean()) for c in np.unique(y)]
    return float(np.mean(per)) if per else float("nan")


def fit(
    model,
    train: PixelPool,
    val: PixelPool,
    unlabelled: PixelPool,
    cfg: TrainConfig,
    n_classes: int,
    rank: int = 0,
    world_size: int = 1,
    on_epoch: Callable[[dict[str, float]], None] | None = None,
    wrap=None,
    sync: Callable[[float], float] | None = None,
) -> FitResult:
    """Train `model` in place; returns the best epoch's state. `wrap(model)` (e.g. DDP) is applied
    for the forward/backward passes; hooks are called on the bare model. `sync(value)` makes the
    ranks of a distributed run agree on the validation score (their mean), so all stop at the same
    epoch: each rank's BatchNorm running statistics are its own, so the scores can differ.

    `cfg.batch_size` is the global batch: with `world_size` ranks each takes 1/world_size of it
    (the sampler gives rank r every world_size-th index of the epoch's sequence, so at every step
    the ranks together hold exactly the pixels of the one-process batch) and DDP averages the
    gradients, so N processes take the same optimiser steps on the same pixels as one process;
    only BatchNorm's batch statistics (per rank, over B/N pixels) differ."""
    import torch

    torch.manual_seed(cfg.seed)
    t0 = time.perf_counter()
    net = wrap(model) if wrap else model
    opt = make_optimizer(model, cfg)
    res = FitResult(state=copy.deepcopy(model.state_dict()))
    if len(train) == 0:
        raise FieldError("train", "pixels", "no labelled training pixels", "check the dataset and the split")
    unl_x = np.concatenate([unlabelled.x, train.x]) if len(unlabelled) else train.x
    rng = np.random.default_rng([cfg.seed, 99])
    if hasattr(model, "pretrain_loss") and cfg.pretrain_epochs > 0:
        for ep in range(cfg.pretrain_epochs):
            model.train()
            total = 0.0
            for _ in range(cfg.steps_per_epoch):
                xb = torch.from_numpy(unl_x[rng.integers(0, len(unl_x), cfg.batch_size)])
                opt.zero_grad()
                loss = model.pretrain_loss(xb)
                loss.backward()
                opt.step()
                total += float(loss.detach())
            res.history.append({"phase": "pretrain", "epoch": ep, "loss": total / cfg.steps_per_epoch})
            if on_epoch:
                on_epoch(res.history[-1])
        opt = make_optimizer(model, cfg)
    if cfg.batch_size % world_size:
        raise FieldError(
            "train",
            "batch_size",
            f"{cfg.batch_size} is not divisible by the {world_size} processes",
            "use a process count that divides the batch size",
        )
    sampler = BalancedSampler(train.y, cfg.batch_size // world_size, cfg.steps_per_epoch, cfg.seed, rank, world_size)
    ce = torch.nn.CrossEntropyLoss()
    ema = None
    if cfg.ema_decay > 0:
        from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

        ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(cfg.ema_decay), use_buffers=True)
    judged = model if ema is None else ema.module  # the weights validated and kept
    planned = cfg.epochs * cfg.steps_per_epoch
    schedule = (
        torch.optim.lr_scheduler.LambdaLR(
            opt, lambda t: 0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * min(t, planned) / planned))
        )
        if cfg.lr_schedule == "cosine"
        else None
    )
    best, since, steps = -math.inf, 0, 0
    for ep in range(cfg.epochs):
        model.train()
        total = 0.0
        batches = sampler.epoch(ep)
        for bi in batches:
            steps += 1
            xb, yb = torch.from_numpy(train.x[bi]), torch.from_numpy(train.y[bi])
            opt.zero_grad()
            loss = ce(net(xb), yb)
            if hasattr(model, "aux_loss"):
                loss = loss + model.aux_loss(torch.from_numpy(unl_x[rng.integers(0, len(unl_x), cfg.batch_size)]))
            loss.backward()
            opt.step()
            if schedule is not None:
                schedule.step()
            if ema is not None:
                ema.update_parameters(model)
            total += float(loss.detach())
        logp = _predict_pool(judged, val.x)
        conf = np.zeros((n_classes, n_classes), np.int64)
        if len(val):
            np.add.at(conf, (val.y, logp.argmax(1)), 1)
        st = _accuracy_stats(conf)
        nll = _balanced_nll(logp, val.y) if len(val) else float("nan")
        rec = {
            "phase": "train",
            "epoch": ep,
            "loss": total / max(1, len(batches)),
            "val_oa": st["oa"],
            "val_aa": st["aa"],
            "val_nll": nll,
        }
        res.history.append(rec)
        if on_epoch:
            on_epoch(rec)
        if not len(val):
            score = -float(rec["loss"])
        else:
            score = {"aa": st["aa"], "oa": st["oa"], "nll": -nll}[cfg.select_on]
        if sync is not None:
            score = sync(score)
        if score > best + 1e-6:
            best, since = score, 0
            res.state, res.best_epoch, res.best_val_aa = copy.deepcopy(judged.state_dict()), ep, st["aa"]
            res.best_step = steps
        else:
            since += 1
            if since >= cfg.patience and steps >= cfg.min_steps:
                break
    res.steps = steps
    model.load_state_dict(res.state)
    model.eval()
    res.train_s = time.perf_counter() - t0
    return res


# --- 6. evaluation on whole images ---------------------------------------------------------------

BOOTSTRAP_DRAWS = 2000


def sample_bootstrap_ci(counts: dict[str, tuple[int, int]], draws: int = BOOTSTRAP_DRAWS, seed: int = 0) -> list[float]:
    """95 % percentile interval of the OA, resampling physical samples with replacement.

    `counts`: sample -> (correct pixels, labelled pixels). Unlike the per-pixel Wilson interval this
    one spreads as much as the samples' accuracies do; it is what says whether another draw of
    test samples could move the OA (docs/perception-classifiers.md). NaN with no sample."""
    if not counts:
        return [float("nan")] * 2
    ok, tot = (np.array([counts[k][i] for k in sorted(counts)], float) for i in (0, 1))
    pick = np.random.default_rng(seed).integers(0, ok.size, size=(draws, ok.size))
    oa = ok[pick].sum(axis=1) / tot[pick].sum(axis=1)
    return [float(v) for v in np.percentile(oa, [2.5, 97.5])]


def paired_sample_bootstrap_ci(
    a: dict[str, tuple[int, int]], b: dict[str, tuple[int, int]], draws: int = BOOTSTRAP_DRAWS, seed: int = 0
) -> list[float]:
    """95 % percentile interval of OA(b) - OA(a) over the same test samples, both models scored on
    the same resampled samples (paired: what the samples share cancels). NaN unless the keys agree."""
    if not a or sorted(a) != sorted(b):
        return [float("nan")] * 2
    keys = sorted(a)
    ok_a, ok_b, tot = (np.array([d[k][i] for k in keys], float) for d, i in ((a, 0), (b, 0), (a, 1)))
    pick = np.random.default_rng(seed).integers(0, len(keys), size=(draws, len(keys)))
    diff = (ok_b[pick].sum(axis=1) - ok_a[pick].sum(axis=1)) / tot[pick].sum(axis=1)
    return [float(v) for v in np.percentile(diff, [2.5, 97.5])]


def _add_sample_counts(
    counts: dict[str, list[int]] | None, im: LabelledImage, lab: np.ndarray, correct: np.ndarray
) -> None:
    """Add the image's correct / labelled pixels per physical sample to `counts` (images without
    sample ids add nothing)."""
    if counts is None or im.instances is None or im.samples is None:
        return
    inst = im.instances[lab]
    n_ok = np.bincount(inst[correct], minlength=len(im.samples))
    n_all = np.bincount(inst, minlength=len(im.samples))
    for q in np.flatnonzero(n_all):
        c = counts.setdefault(im.samples[q], [0, 0])
        c[0] += int(n_ok[q])
        c[1] += int(n_all[q])


def evaluate(
    images: list[LabelledImage],
    mnf: MNFTransform,
    run: Callable[[np.ndarray], np.ndarray],
    n_classes: int,
    input_kind: str,
    patch_px: int = 1,
    rows: int = 32,
    pieces: list | None = None,
) -> dict[str, Any]:
    """Confusion and figures over every labelled pixel (targets >= 0) of `images`. For patch
    models the neighbourhood features come from every usable pixel of the image, as at inference.
    `pieces`, if given, receives each image's piece means (as in gather_pool)."""
    conf = np.zeros((n_classes, n_classes), np.int64)
    per_sample: dict[str, list[int]] = {}
    for im in images:
        feats = image_features(im, mnf, rows)
        _add_pieces(pieces, im, feats)
        lab = im.targets >= 0
        probs = predict_features(feats, lab, run, n_classes, input_kind, patch_px)
        pred = np.argmax(probs[lab], axis=1)
        truth = im.targets[lab].astype(np.int64)
        np.add.at(conf, (truth, pred), 1)
        _add_sample_counts(per_sample, im, lab, pred == truth)
        del feats, probs
    out = _accuracy_stats(conf)
    out["confusion"] = conf.tolist()
    if per_sample:  # dataset sources: the interval over physical samples, and how many there were
        out["oa_ci95_by_sample"] = sample_bootstrap_ci(per_sample)
        out["n_samples"] = len(per_sample)
        out["sample_counts"] = {k: per_sample[k] for k in sorted(per_sample)}
    return out


def torch_run(model) -> Callable[[np.ndarray], np.ndarray]:
    import torch

    def run(x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return torch.softmax(model(torch.from_numpy(np.ascontiguousarray(x, np.float32))), 1).numpy()

    return run


# --- 7. all of it ----------------------------------------------------------------------------------


@dataclass
class TrainResult:
    model: Any
    mnf: MNFTransform
    labels: tuple[str, ...]
    fit: FitResult
    pools: dict[str, int]
    mnf_s: float
    pool_s: float
    test: dict[str, Any] | None
    config: TrainConfig
    object_model: Any = None  # perception.object_model.ObjectSpectrumModel (dataset sources), or None
    objects: dict[str, Any] | None = None  # its figures: pieces per split, validation / test accuracy


def train_model(
    source: PixelSource,
    cfg: TrainConfig,
    *,
    evaluate_test: bool = True,
    rank: int = 0,
    world_size: int = 1,
    on_epoch=None,
    on_stage: Callable[[str], None] | None = None,
    mnf: MNFTransform | None = None,
    wrap=None,
    sync: Callable[[float], float] | None = None,
) -> TrainResult:
    from spectralgrasp.perception.models import build_model, get_spec
    from spectralgrasp.perception.models.standardise import set_input_statistics

    spec = get_spec(cfg.model)
    say = on_stage or (lambda s: None)
    t0 = time.perf_counter()
    if len(source.labels) < 2:
        raise FieldError(
            "train",
            "labels",
            f"{len(source.labels)} class ({list(source.labels)}): a classifier needs at least two",
            "label pixels of at least two materials",
        )
    if mnf is None:
        say("fitting MNF on the training pixels")
        mnf = fit_source_mnf(source, cfg)
    t1 = time.perf_counter()
    n_cls = len(source.labels)
    # The object-level model's piece means are taken in the passes below (rank 0, sources with pieces)
    with_pieces = rank == 0 and all(im.instances is not None for ims in source.images.values() for im in ims)
    pieces: dict[str, list] = {"train": [], "validation": [], "test": []}
    say(f"gathering pixels ({mnf.n_components} MNF components)")
    train, unl = gather_pool(
        source.images["train"],
        n_cls,
        mnf,
        cfg.max_train_per_class,
        cfg.max_unlabelled,
        cfg.seed,
        spec.input,
        spec.patch_px,
        cfg.block_rows,
        pieces["train"] if with_pieces else None,
    )
    val, _ = (
        gather_pool(
            source.images.get("validation", []),
            n_cls,
            mnf,
            cfg.max_validation_per_class,
            0,
            cfg.seed + 1,
            spec.input,
            spec.patch_px,
            cfg.block_rows,
            pieces["validation"] if with_pieces else None,
        )
        if source.images.get("validation")
        else (PixelPool(train.x[:0], train.y[:0]), None)
    )
    t2 = time.perf_counter()
    model = build_model(cfg.model, mnf.n_components, n_cls, cfg.seed)
    set_input_statistics(model, train.x)  # the published models' fixed input standardisation
    say(f"training {cfg.model} on {len(train)} pixels ({len(unl)} unlabelled), validating on {len(val)}")
    res = fit(model, train, val, unl, cfg, n_cls, rank, world_size, on_epoch, wrap=wrap, sync=sync)
    test = None
    if evaluate_test and source.images.get("test"):
        say("evaluating on the test split")
        test = evaluate(
            source.images["test"],
            mnf,
            torch_run(model),
            n_cls,
            spec.input,
            spec.patch_px,
            cfg.block_rows,
            pieces["test"] if with_pieces else None,
        )
    obj_model = obj_figures = None
    if with_pieces:
        say("fitting the object-level model on the training pieces")
        obj_model, obj_figures = fit_pieces_object_model(pieces, source.labels, mnf.n_components)
    return TrainResult(
        model,
        mnf,
        source.labels,
        res,
        {"train": len(train), "validation": len(val), "unlabelled": len(unl)},
        t1 - t0,
        t2 - t1,
        test,
        cfg,
        obj_model,
        obj_figures,
    )


def _stack(parts: list, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The (mean features, class) pairs of several images as one (n, k) array and one (n,) array."""
    if not parts:
        return np.zeros((0, k)), np.zeros(0, np.int64)
    return np.concatenate([x for x, _ in parts]), np.concatenate([y for _, y in parts])


def fit_pieces_object_model(pieces: dict[str, list], labels: tuple[str, ...], k: int) -> tuple[Any, dict[str, Any]]:
    """The object-level discriminant (perception/object_model.py) on the training split's piece
    means, scored on the validation (and test, where collected) pieces: label accuracy, and the
    share at or above the object stage's default confidence (what would not abstain)."""
    from spectralgrasp.perception.object_model import fit_object_model
    from spectralgrasp.perception.objects import ObjectConfig

    x, y = _stack(pieces["train"], k)
    try:
        model = fit_object_model(x, y, labels)
    except FieldError as e:  # too few pieces: the pixel model is still usable; objects average its pixels
        return None, {"train_pieces": int(y.size), "skipped": str(e)}
    figures: dict[str, Any] = {"train_pieces": int(y.size)}
    min_conf = ObjectConfig().min_confidence
    for split in ("validation", "test"):
        xs, ys = _stack(pieces.get(split, []), k)
        if ys.size == 0:
            continue
        p = model.predict_proba(xs)
        right = p.argmax(1) == ys
        figures[split] = {
            "pieces": int(ys.size),
            "accuracy": float(right.mean()),
            "confident_and_right": float(np.mean(right & (p.max(1) >= min_conf))),
        }
    return model, figures


def model_card(result: TrainResult, source: PixelSource, command: str | None = None) -> str:
    from spectralgrasp.perception.models import get_spec

    spec = get_spec(result.config.model)
    t = result.test
    lines = [
        f"# Model card: {spec.name}",
        "",
        f"- Network: {spec.summary}. Source: {spec.source}.",
        f"- Input: {spec.input} of {result.mnf.n_components} "
        + ("standardised bands" if result.config.features == "bands" else "MNF components")
        + (f", {spec.patch_px} x {spec.patch_px} patches" if spec.input == "patch" else "")
        + (
            f" (fitted once on the training pixels: {result.mnf.rule})"
            if result.config.features == "bands"
            else f" (MNF fitted once on the training pixels: {result.mnf.rule}; regularisation "
            f"{result.mnf.regularisation:g})"
        )
        + ".",
        f"- Labels: {', '.join(result.labels)} ({source.description.get('label', '')}).",
        f"- Data: {source.description.get('data')}",
        f"- Split: {source.description.get('split')}",
        f"- Training pixels (per-class capped draw): {result.pools}; seed {result.config.seed}; "
        f"best epoch {result.fit.best_epoch} (validation AA {result.fit.best_val_aa:.4f}); "
        f"training {result.fit.train_s:.1f} s + MNF {result.mnf_s:.1f} s + pixel gathering {result.pool_s:.1f} s.",
    ]
    if t:
        lines.append(
            f"- Test split (every labelled pixel of the test images, {t['n']} pixels): OA {t['oa']:.4f} "
            f"(95 % CI {t['oa_ci95'][0]:.4f}-{t['oa_ci95'][1]:.4f}, pixels treated as independent), "
            f"AA {t['aa']:.4f}, kappa {t['kappa']:.4f}."
        )
    if result.objects and "skipped" in result.objects:
        lines.append(f"- No object-level model: {result.objects['skipped']}")
    if result.object_model is not None and result.objects:
        o = result.objects
        line = (
            f"- Object-level model (linear discriminant on a piece's mean MNF features, "
            f"perception/object_model.py): fitted on {o['train_pieces']} training pieces"
        )
        for split in ("validation", "test"):
            if split in o:
                line += (
                    f"; {split}: {o[split]['accuracy']:.4f} of {o[split]['pieces']} pieces right "
                    f"({o[split]['confident_and_right']:.4f} right at confidence >= 0.6)"
                )
        lines.append(line + ".")
    if command:
        lines += ["", "Made by:", "", f"    {command}"]
    lines += ["", "Training configuration:", "", "```", str(asdict(result.config)), "```", ""]
    return "\n".join(lines)


def save_result(
    out: str | Path, result: TrainResult, source: PixelSource, command: str | None = None, rank: int = 0
) -> Path | None:
    """Write the model dir (rank 0 only; other ranks return None)."""
    if rank != 0:
        return None
    from spectralgrasp.perception.modeldir import write_model_dir
    from spectralgrasp.perception.models import get_spec

    spec = get_spec(result.config.model)
    config = {
        "model": spec.name,
        "input": spec.input,
        "patch_px": spec.patch_px,
        "source": spec.source,
        "wavelength_nm": [float(v) for v in result.mnf.wavelength_nm],
        "train": asdict(result.config),
        "data": source.description.get("data"),
        "split": source.description.get("split"),
        "pools": result.pools,
        "best_epoch": result.fit.best_epoch,
        "train_s": result.fit.train_s,
        "history": result.fit.history,
        "test": {k: v for k, v in (result.test or {}).items()},
        "command": command,
    }
    if result.objects:
        config["objects"] = result.objects
    return write_model_dir(
        out,
        config=config,
        labels=result.labels,
        mnf=result.mnf,
        model=result.model,
        card=model_card(result, source, command),
        object_model=result.object_model,
    )


__all__ = [
    "TrainConfig",
    "PixelPool",
    "FitResult",
    "TrainResult",
    "BalancedSampler",
    "fit_source_mnf",
    "gather_pool",
    "fit_pieces_object_model",
    "make_optimizer",
    "fit",
    "evaluate",
    "train_model",
    "save_result",
    "model_card",
    "torch_run",
]
