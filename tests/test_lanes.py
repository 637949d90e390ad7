"""The suite's fullstack lanes (conftest.balanced_lanes): longest first into the least-loaded lane."""

from __future__ import annotations

from lanes import DEFAULT_STACK_S, balanced_lanes


def test_lanes_balance_measured_durations() -> None:
    ids = ["a", "b", "c", "d", "e"]
    lanes = balanced_lanes(ids, 2, {"a": 100.0, "b": 60.0, "c": 50.0, "d": 40.0, "e": 10.0})
    assert lanes == [0, 1, 1, 0, 1]  # a+d = 140, b+c+e = 120: LPT's order, not alternation's 160 / 100
    load = [sum(t for t, lane in zip((100, 60, 50, 40, 10), lanes, strict=True) if lane == j) for j in (0, 1)]
    assert max(load) == 140


def test_unknown_tests_count_the_default_and_the_order_is_deterministic() -> None:
    ids = ["x", "y", "z"]
    assert balanced_lanes(ids, 2, {"x": DEFAULT_STACK_S + 1}) == [0, 1, 1]
    assert balanced_lanes(ids, 2, {}) == [0, 1, 0]  # equal costs: in collection order, alternating
    assert balanced_lanes(ids, 1, {}) == [0, 0, 0]
