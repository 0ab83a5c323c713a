"""The target decider: which piece to pick next, and into which bin.

Rules (in this order, each one a reason a piece is left for the next scan):

1. abstained (no label) -> left: a rescan after the heap has changed may see it better;
2. no bin for its material in the configuration -> the reject bin if one is configured, else left;
3. covered (something lies on it) -> left: lifting it would drag the piece on top along;
4. no suction point whose cup footprint fits, or the point is outside the robot's reachable
   area -> left (unreachable);
5. of the rest, top-most first: a piece that others lie on (the top of a heap) before a loose
   one, then the more confident, then the one with more clearance around the cup.

Plain data in, plain data out; no state between picks (the cell rescans after every pick).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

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


def decide(
    objects: Sequence[DetectedObject], config: DecisionConfig = DecisionConfig(), labels: Sequence[str] | None = None
) -> PickDecision:
    """The next pick (or none, with the reason) and why every other piece was left."""
    if config.bins:
        bins = dict(config.bins)
    else:
        names = labels if labels is not None else sorted({o.label for o in objects if o.label})
        bins = default_bins(names)
    skipped: list[tuple[int, str]] = []
    ready: list[tuple[tuple, DetectedObject, str, tuple[float, float]]] = []
    covers_count: dict[int, int] = {}
    for o in objects:
        for j in o.covered_by:
            covers_count[j] = covers_count.get(j, 0) + 1
    for o in objects:
        if o.label is None:
            skipped.append((o.object_id, o.reason or "abstained"))
            continue
        if o.confidence < config.min_confidence:
            skipped.append(
                (o.object_id, f"confidence {o.confidence:.2f} below the decider's {config.min_confidence:.2f}")
            )
            continue
        b = bins.get(o.label, config.reject_bin)
        if b is None:
            skipped.append((o.object_id, f"no bin for {o.label!r} in the configuration and no reject bin"))
            continue
        if o.covered:
            skipped.append((o.object_id, f"covered by {list(o.covered_by)}" if o.covered_by else "covered"))
            continue
        fits = [s for s in o.suction if s.footprint_fits]
        if not fits:
            skipped.append((o.object_id, o.reason or "no suction point"))
            continue
        reach = [s for s in fits if _reachable(s.xy_mm, config.reachable_mm)]
        if not reach:
            skipped.append((o.object_id, "unreachable: no suction point inside the reachable area"))
            continue
        s = reach[0]
        key = (-covers_count.get(o.object_id, 0), -o.confidence, -s.clearance_mm, o.object_id)
        ready.append((key, o, b, s.xy_mm))
    if not ready:
        why = "nothing to pick: " + (
            "no pieces seen" if not objects else f"all {len(objects)} pieces left (see skipped)"
        )
        return PickDecision(None, None, None, None, why, tuple(skipped))
    ready.sort(key=lambda t: t[0])
    key, o, b, xy = ready[0]
    n_on = -key[0]
    why = (
        f"{o.label} at confidence {o.confidence:.2f}, uncovered"
        + (f", on top of {n_on} piece(s)" if n_on else "")
        + f", cup clearance {-key[2]:.1f} mm"
    )
    for _, other, _, _ in ready[1:]:
        skipped.append((other.object_id, "waits: another piece is picked first"))
    return PickDecision(o.object_id, o.label, b, xy, why, tuple(skipped))


__all__ = ["DecisionConfig", "decide", "default_bins"]
