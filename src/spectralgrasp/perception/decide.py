"""The target decider: which piece to pick next, and into which bin. The one decider of the project:
perception's pipeline, the ground-truth oracle and the sorting loop all call `decide`.

Rules (in this order, each one a reason a piece is left for the next scan):

1. abstained (no label) -> left: a rescan after the heap has changed may see it better;
2. below `min_confidence` -> left;
3. no bin for its material (its label, else its fibre: 'wool/black' -> 'wool') -> the reject bin if
   one is configured, else left;
4. covered (something lies on it) -> left: lifting it would drag the piece on top along;
5. no suction point, or the chosen point is within `exclusion_radius_mm` (default: the cup's radius)
   of a spot whose retries are used up (`excluded_xy_mm`) -> left;
6. no suction point whose cup footprint fits, or the point is outside the robot's reachable area ->
   left (unreachable). With `partial_footprint_frac` set, a piece whose best point clears its edges
   by at least that fraction of the cup's radius is a candidate too, taken only when no piece has a
   whole footprint;
7. of the rest, in the configured `order`: "heap_top" (perception's default) takes a piece that
   others lie on (the top of a heap) before a loose one, then the more confident, then the one with
   more clearance around the cup; "clearance" (the cell's rule, `cell_rules`) takes the largest
   clearance first.

Plain data in, plain data out; no state between picks (the cell rescans after every pick).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping, Sequence

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.types import DetectedObject, PickDecision


def default_bins(labels: Sequence[str]) -> dict[str, str]:
    """One bin per fibre ('linen/black' -> 'linen'), as in the paper's sorting experiment."""
    return {lab: lab.split("/")[0] for lab in labels}


@dataclass(frozen=True)
class DecisionConfig:
    bins: Mapping[str, str] = field(default_factory=dict)  # material label -> bin name; empty: one bin per fibre
    reject_bin: str | None = None  # where pieces of unmapped materials go; None: leave them
    min_confidence: float = 0.0  # extra gate on top of the objects' own abstain threshold
    reachable_mm: tuple[float, float, float, float] | None = None  # x0, y0, x1, y1 the cup can reach; None: all
    order: Literal["heap_top", "clearance"] = "heap_top"  # rule 7 of the module docstring
    partial_footprint_frac: float | None = None  # rule 6: None: a piece needs a whole cup footprint

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "decision config") -> "DecisionConfig":
        unknown = set(d) - {"bins", "reject_bin", "min_confidence", "reachable_mm"}
        if unknown:
            raise FieldError(
                source, sorted(unknown)[0], "unknown key", "use bins, reject_bin, min_confidence, reachable_mm"
            )
        bins = d.get("bins", {})
        if not isinstance(bins, Mapping) or not all(isinstance(k, str) and isinstance(v, str) for k, v in bins.items()):
            raise FieldError(
                source,
                "bins",
                "expected a mapping of material label to bin name",
                'e.g. {"linen/black": "linen", "wool/black": "wool"}',
            )
        reach = d.get("reachable_mm")
        if reach is not None:
            if len(reach) != 4 or not (reach[2] > reach[0] and reach[3] > reach[1]):
                raise FieldError(
                    source, "reachable_mm", f"expected [x0, y0, x1, y1] with x1 > x0, y1 > y0, got {reach}"
                )
            reach = tuple(float(v) for v in reach)
        return cls(
            bins=dict(bins),
            reject_bin=d.get("reject_bin"),
            min_confidence=float(d.get("min_confidence", 0.0)),
            reachable_mm=reach,
        )


def _reachable(xy: tuple[float, float], box: tuple[float, float, float, float] | None) -> bool:
    return box is None or (box[0] <= xy[0] <= box[2] and box[1] <= xy[1] <= box[3])


def _bin(label: str, bins: Mapping[str, str], reject_bin: str | None) -> str | None:
    return bins.get(label) or bins.get(label.split("/")[0]) or reject_bin


def decide(
    objects: Sequence[DetectedObject],
    config: DecisionConfig = DecisionConfig(),
    labels: Sequence[str] | None = None,
    *,
    cup_radius_mm: float | None = None,
    excluded_xy_mm: Sequence[tuple[float, float]] = (),
    exclusion_radius_mm: float | None = None,
) -> PickDecision:
    """The next pick (or none, with the reason) and why every other piece was left (module docstring).

    `cup_radius_mm` is needed for partial footprints and as the default exclusion radius."""
    if config.partial_footprint_frac is not None and cup_radius_mm is None:
        raise FieldError("decide", "cup_radius_mm", "needed with partial_footprint_frac", "pass the cell's cup radius")
    if exclusion_radius_mm is None:
        exclusion_radius_mm = cup_radius_mm if cup_radius_mm is not None else 0.0
    if config.bins:
        bins = dict(config.bins)
    else:
        names = labels if labels is not None else sorted({o.label for o in objects if o.label})
        bins = default_bins(names)
    skipped: list[tuple[int, str]] = []
    whole: list[tuple[tuple, DetectedObject, str, tuple[float, float], float]] = []
    partial: list[tuple[tuple, DetectedObject, str, tuple[float, float], float]] = []
    covers_count: dict[int, int] = {}
    for o in objects:
        for j in o.covered_by:
            covers_count[j] = covers_count.get(j, 0) + 1
    for pos, o in enumerate(objects):
        if o.label is None:
            why = (
                o.reason if o.reason.startswith("abstained") else f"abstained: {o.reason}" if o.reason else "abstained"
            )
            skipped.append((o.object_id, why))
            continue
        if o.confidence < config.min_confidence:
            skipped.append(
                (o.object_id, f"confidence {o.confidence:.2f} below the decider's {config.min_confidence:.2f}")
            )
            continue
        b = _bin(o.label, bins, config.reject_bin)
        if b is None:
            skipped.append((o.object_id, f"no bin for {o.label!r} in the configuration and no reject bin"))
            continue
        if o.covered:
            skipped.append((o.object_id, f"covered by {list(o.covered_by)}" if o.covered_by else "covered"))
            continue
        if not o.suction:
            skipped.append((o.object_id, o.reason or "no suction point"))
            continue
        fits = [s for s in o.suction if s.footprint_fits]
        s = fits[0] if fits else o.suction[0]
        if any(math.hypot(s.xy_mm[0] - ex, s.xy_mm[1] - ey) < exclusion_radius_mm for ex, ey in excluded_xy_mm):
            skipped.append((o.object_id, "retries used up here"))
            continue
        if fits:
            reach = [f for f in fits if _reachable(f.xy_mm, config.reachable_mm)]
            if not reach:
                skipped.append((o.object_id, "unreachable: no suction point inside the reachable area"))
                continue
            s, pool = reach[0], whole
        elif config.partial_footprint_frac is not None:
            need = config.partial_footprint_frac * float(cup_radius_mm)  # type: ignore[arg-type]
            if s.clearance_mm < need:
                skipped.append((o.object_id, f"clearance {s.clearance_mm:.1f} mm < {need:.1f}"))
                continue
            if not _reachable(s.xy_mm, config.reachable_mm):
                skipped.append((o.object_id, "unreachable: no suction point inside the reachable area"))
                continue
            pool = partial
        else:
            skipped.append((o.object_id, o.reason or "no suction point whose cup footprint fits"))
            continue
        if config.order == "heap_top":
            key: tuple = (-covers_count.get(o.object_id, 0), -o.confidence, -s.clearance_mm, o.object_id)
        else:
            key = (-s.clearance_mm, pos)
        pool.append((key, o, b, s.xy_mm, s.clearance_mm))
    ready = whole or partial
    if not ready:
        why = "nothing to pick: " + (
            "no pieces seen"
            if not objects
            else f"all {len(objects)} pieces left ({'; '.join(sorted({r for _, r in skipped}))})"
        )
        return PickDecision(None, None, None, None, why, tuple(skipped))
    ready.sort(key=lambda t: t[0])
    _, o, b, xy, clearance = ready[0]
    n_on = covers_count.get(o.object_id, 0)
    why = (
        f"{o.label} at confidence {o.confidence:.2f}, uncovered"
        + (f", on top of {n_on} piece(s)" if n_on else "")
        + ("" if ready is whole else ", best partial footprint")
        + f", cup clearance {clearance:.1f} mm"
    )
    for _, other, _, _, _ in ready[1:]:
        skipped.append((other.object_id, "waits: another piece is picked first"))
    return PickDecision(o.object_id, o.label, b, xy, why, tuple(skipped))


def cell_rules(bins: Mapping[str, str]) -> DecisionConfig:
    """The sorting cell's rules: bins by fibre, the largest clearance first, and a partial cup footprint
    (at least 0.6 of the cup's radius clear) when no piece has a whole one: the physics then decides
    whether the cup takes it."""
    return DecisionConfig(bins=dict(bins), order="clearance", partial_footprint_frac=0.6)


__all__ = ["DecisionConfig", "cell_rules", "decide", "default_bins"]
