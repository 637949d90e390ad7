"""One figure of a flight (real runs against ours) and the box it must fall in.

A figure is measured on every real run of the reference (``real``: one value per run) and on our flight (``ours``).
The box is the span of the real runs widened by the figure's tolerance: ``timing`` 10 % or 1 s (whichever is wider),
``speed`` 10 %, ``altitude`` and ``radius`` 0.5 m (docs/fidelity.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Tolerance = Literal["timing", "speed", "altitude", "radius", "info"]


@dataclass(frozen=True)
class Figure:
    phase: str
    name: str
    unit: str
    real: tuple[float, ...]
    ours: float
    tolerance: Tolerance

    def box(self) -> tuple[float, float]:
        lo, hi = min(self.real), max(self.real)
        if self.tolerance == "timing":
            return lo - max(0.1 * abs(lo), 1.0), hi + max(0.1 * abs(hi), 1.0)
        if self.tolerance == "speed":
            return lo - 0.1 * abs(lo), hi + 0.1 * abs(hi)
        if self.tolerance in ("altitude", "radius"):
            return lo - 0.5, hi + 0.5
        return -math.inf, math.inf  # "info": printed, not judged

    def inside(self) -> bool:
        lo, hi = self.box()
        return math.isfinite(self.ours) and lo <= self.ours <= hi

    def ratio(self) -> float:
        mid = sum(self.real) / len(self.real)
        return self.ours / mid if mid else math.nan


def table(figures: list[Figure]) -> str:
    """The figures as a fixed-width text table: phase, figure, real runs, ours, ratio, box, verdict."""
    rows = [("phase", "figure", "real", "ours", "ratio", "box", "")]
    for f in figures:
        lo, hi = f.box()
        box = "-" if f.tolerance == "info" else f"{lo:.2f}..{hi:.2f}"
        verdict = "" if f.tolerance == "info" else ("ok" if f.inside() else "OUT")
        real = " / ".join(f"{v:.2f}" for v in f.real)
        rows.append((f.phase, f"{f.name} [{f.unit}]", real, f"{f.ours:.2f}", f"{f.ratio():.2f}", box, verdict))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)
