"""The cross-platform check fails beyond each tolerance and passes within it (tests/cross_platform.py)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from tests.cross_platform import DETECTION_M, OBSERVATION_SHARE, check


def _recall_row(**keys):
    row = {**keys, "n_query": 200}
    for k, value in (("R@1", 30.0), ("R@5", 50.0), ("R@10", 60.0)):
        row.update({k: value, f"{k}_ci_low": value - 6, f"{k}_ci_high": value + 5})
    return row


@pytest.fixture
def reference():
    rng = np.random.default_rng(0)
    utimes = np.repeat([100, 200, 300], 4)
    x, y = rng.uniform(0, 50, 12), rng.uniform(0, 50, 12)
    return {
        "detections": {"s1": {"utime": utimes.tolist(), "x": x.tolist(), "y": y.tolist()}},
        "landmarks": {"x": x[:5].tolist(), "y": y[:5].tolist()},
        "observations": {"s1": {"all": 1000, "spl": 300}, "s2": {"all": 900, "spl": 250}},
        "recall_overall": [_recall_row(session="s2", method="sl", landmarks="all")],
        "recall_by_distance": [_recall_row(method="cl", variant="true", distance=10.0)],
    }


def test_a_run_agrees_with_itself_and_within_tolerances(reference):
    assert check(reference, reference) == []
    here = copy.deepcopy(reference)
    det = here["detections"]["s1"]
    det["x"] = [v + 0.6 * DETECTION_M for v in det["x"]]
    order = [3, 2, 1, 0, *range(4, 12)]  # another order within a local map
    for k in det:
        det[k] = [det[k][i] for i in order]
    here["observations"]["s1"]["all"] += int(OBSERVATION_SHARE * 1000)
    here["recall_overall"][0]["R@1"] = 24.0  # the interval's low end
    assert check(here, reference) == []


@pytest.mark.parametrize(
    "change, expected",
    [
        (lambda h: h["detections"]["s1"]["x"].__setitem__(5, h["detections"]["s1"]["x"][5] + 2 * DETECTION_M), "moved"),
        (lambda h: h["detections"]["s1"]["utime"].__setitem__(0, 200), "local map 100"),
        (lambda h: [h["detections"]["s1"][k].pop() for k in ("utime", "x", "y")], "11 against 12"),
        (lambda h: [h["landmarks"][k].pop() for k in ("x", "y")], "landmarks: 4 against 5"),
        (lambda h: h["landmarks"]["y"].__setitem__(0, h["landmarks"]["y"][0] - 0.05), "landmarks: one moved"),
        (lambda h: h["observations"]["s2"].__setitem__("spl", 247), "observations s2 spl"),
        (lambda h: h["recall_overall"][0].__setitem__("R@5", 55.5), "outside the reference's [44.00, 55.00]"),
        (lambda h: h["recall_by_distance"][0].__setitem__("n_query", 190), "190 queries against 200"),
        (lambda h: h["recall_by_distance"].clear(), "missing"),
    ],
)
def test_each_departure_beyond_its_tolerance_fails(reference, change, expected):
    here = copy.deepcopy(reference)
    change(here)
    failures = check(here, reference)
    assert failures and any(expected in f for f in failures), failures
