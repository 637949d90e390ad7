"""The suite's fullstack lanes: each ``fullstack`` test goes into one of a few xdist groups (conftest.py), balanced by
the tests' measured durations (``tests/durations.json``: test id -> seconds, written by a run with
``FLYCAM_RECORD_DURATIONS=FILE``)."""

from __future__ import annotations

import json
from pathlib import Path

DURATIONS = Path(__file__).resolve().parent / "durations.json"
DEFAULT_STACK_S = 60.0  # s a fullstack test not in DURATIONS counts for when the lanes are balanced


def measured_durations() -> dict[str, float]:
    """Test id -> seconds from ``tests/durations.json`` (empty if absent or unreadable: the lanes then alternate)."""
    try:
        data = json.loads(DURATIONS.read_text())
    except (OSError, ValueError):
        return {}
    return {str(k): float(v) for k, v in data.items() if isinstance(v, (int, float))} if isinstance(data, dict) else {}


def balanced_lanes(ids: list[str], lanes: int, durations: dict[str, float] | None = None) -> list[int]:
    """The lane of each test: longest first into the lane with the least time so far (ties: the lower lane, the
    earlier test), deterministic for every worker."""
    known = measured_durations() if durations is None else durations
    cost = [known.get(i, DEFAULT_STACK_S) for i in ids]
    load = [0.0] * max(1, lanes)
    out = [0] * len(ids)
    for k in sorted(range(len(ids)), key=lambda k: (-cost[k], k)):
        lane = min(range(len(load)), key=lambda j: (load[j], j))
        out[k] = lane
        load[lane] += cost[k]
    return out
