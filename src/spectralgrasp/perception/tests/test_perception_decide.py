"""Target decider: confident, uncovered, top-most first; the others left with a reason."""

import dataclasses
import time

import numpy as np
import pytest

from spectralgrasp.errors import FieldError
from spectralgrasp.perception.decide import DecisionConfig, decide
from spectralgrasp.perception.types import DetectedObject, SuctionCandidate

M = np.zeros((4, 4), bool)


def _obj(i, label, conf=0.9, covered_by=(), fits=True, xy=(0.0, 0.0), clearance=20.0, reason=""):
    s = (SuctionCandidate(xy, clearance, clearance, True),) if fits else ()
    return DetectedObject(
        i,
        label,
        conf,
        {},
        M,
        2500.0,
        xy,
        0.0,
        (50.0, 50.0),
        (0, 0, 1, 1),
        bool(covered_by),
        suction=s,
        reason=reason,
        covered_by=tuple(covered_by),
    )


def test_order_and_reasons():
    objs = [
        _obj(1, "wool/black", 0.99, covered_by=(3,)),  # under 3
        _obj(2, None, 0.4, reason="abstained: confidence 0.40"),
        _obj(3, "silk/black", 0.80),  # lies on 1: top of a heap
        _obj(4, "linen/black", 0.99),  # loose, more confident
        _obj(5, "acetate/black", 0.95, fits=False, reason="no suction point: too small"),
    ]
    d = decide(objs)
    assert d.object_id == 3 and d.bin_name == "silk" and "on top of 1" in d.reason
    why = dict(d.skipped)
    assert "covered by [3]" in why[1]
    assert why[2].startswith("abstained")
    assert "no suction point" in why[5]
    assert "waits" in why[4]
    # without the heap, the more confident loose piece goes first
    d = decide([objs[3], _obj(6, "wool/white", 0.7)])
    assert d.object_id == 4 and d.bin_name == "linen"


def test_bins_from_configuration_reject_bin_and_reach():
    objs = [_obj(1, "wool/black", xy=(300.0, 0.0)), _obj(2, "cotton/white", 0.99), _obj(3, "silk/black", 0.6)]
    cfg = DecisionConfig.from_dict(
        {"bins": {"wool/black": "B1", "silk/black": "B2"}, "reachable_mm": [-200, -200, 200, 200]}
    )
    d = decide(objs, cfg)
    assert d.object_id == 3 and d.bin_name == "B2"
    why = dict(d.skipped)
    assert "unreachable" in why[1] and "no bin" in why[2]
    d = decide(objs, DecisionConfig(bins={"wool/black": "B1"}, reject_bin="reject"))
    assert d.object_id == 2 and d.bin_name == "reject"


def test_nothing_to_pick_says_why():
    d = decide([])
    assert d.object_id is None and "no pieces" in d.reason
    d = decide([_obj(1, None, 0.3, reason="abstained")])
    assert d.object_id is None and d.skipped == ((1, "abstained"),)


def test_bad_configuration_is_refused():
    with pytest.raises(FieldError, match="bins"):
        DecisionConfig.from_dict({"bins": ["wool"]})
    with pytest.raises(FieldError, match="bogus"):
        DecisionConfig.from_dict({"bogus": 1})
    with pytest.raises(FieldError, match="reachable_mm"):
        DecisionConfig.from_dict({"reachable_mm": [0, 0, -1, 5]})


def test_decision_is_fast():
    objs = [_obj(i, "wool/black", 0.5 + i / 100, covered_by=(i + 1,) if i % 3 == 0 else ()) for i in range(40)]
    t0 = time.perf_counter()
    for _ in range(20):
        decide(objs)
    assert (time.perf_counter() - t0) / 20 < 0.02


def _partial(i, label, clearance, xy=(0.0, 0.0)):
    o = _obj(i, label, 1.0, xy=xy, clearance=clearance)
    return dataclasses.replace(o, suction=(SuctionCandidate(xy, clearance, clearance, False),))


def test_cell_rules_largest_clearance_first_then_partial_footprints_and_used_up_spots():
    from spectralgrasp.perception.decide import cell_rules

    bins = {"wool": "B_wool", "silk": "B_silk"}
    rules = cell_rules(bins)
    a, b = _obj(1, "wool/black", 0.6, clearance=18.0), _obj(2, "silk/black", 0.99, clearance=25.0, xy=(50.0, 0.0))
    d = decide([a, b], rules, cup_radius_mm=15.0)
    assert d.object_id == 2 and d.bin_name == "B_silk"  # clearance, not confidence, decides; bins by fibre
    # a whole footprint beats any partial one; partial ones only when no piece has a whole footprint
    p = _partial(3, "wool/black", 12.0, xy=(0.0, 80.0))
    assert decide([p, a], rules, cup_radius_mm=15.0).object_id == 1
    d = decide([p, _partial(4, "wool/black", 8.0)], rules, cup_radius_mm=15.0)
    assert d.object_id == 3 and "partial" in d.reason and "8.0 mm < 9.0" in dict(d.skipped)[4]
    # a spot whose retries are used up is left; within a cup radius of it is the same spot
    d = decide([a, b], rules, cup_radius_mm=15.0, excluded_xy_mm=[(52.0, 3.0)])
    assert d.object_id == 1 and dict(d.skipped)[2] == "retries used up here"
    # perception's default rules never take a partial footprint
    assert decide([p]).object_id is None
    with pytest.raises(FieldError, match="cup_radius_mm"):
        decide([p], rules)
