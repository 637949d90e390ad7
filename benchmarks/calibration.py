"""Machine calibration measured in the same run as a benchmark, so that figures from different machines compare.

Two fixed loads, timed in this process on one core:
- ``python_loop_s``: a pure-Python loop of 10 M iterations of ``s += i`` (the interpreter's speed: what the
  Python-bound benchmarks, fleet and agents, pay per message). Issue 12 quotes 3.3 s on the 2-core dev machine.
- ``numba_kernel_s``: 100 M iterations of the logistic map ``x = 3.9 x (1 - x)`` in one numba kernel, compiled
  (eager signature) before it is timed: a serial chain of float multiply-adds, deterministic, no memory traffic
  (the speed of one core running compiled code: what physics, campaign and sensitivity pay per vehicle-step).

Each is the best of ``repeats`` timings (the least disturbed by other load). A benchmark measures the calibration
before and after its work (``Calibration.measure`` then ``.again()``) and reports the mean; the spread between the
two says how steady the machine was. Figures are then expressed in calibration units:
- a rate R (things per wall second) becomes R x t_cal: things per *calibration-second*;
- a duration T (wall seconds) becomes T / t_cal: *calibration loops*;
- a CPU share C (fraction of a core per vehicle) becomes C / t_cal: calibration loops of work per vehicle-second.
On a machine twice as fast both the figure and t_cal halve (or double), so the normalised figure stays put.

    python benchmarks/calibration.py       # prints the calibration alone (last line: JSON)
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from numba import njit

PYTHON_LOOP_ITERATIONS = 10_000_000
NUMBA_KERNEL_ITERATIONS = 100_000_000
# Issue 12 quotes 3.3 s for "10 M s += i" on the dev machine; this loop (locals inside a function, Python 3.11) takes
# 0.4-0.5 s there when quiet (a module-level loop over globals: 0.8 s CPU). Compare figures against this module's
# numbers only.
REFERENCE = "2-core dev machine of this project"


@njit("float64(int64)", cache=False, nogil=True)
def logistic_chain(n: int) -> float:
    """``n`` steps of the logistic map from x = 0.3 (eagerly compiled: importing this module compiles it)."""
    x = 0.3
    for _ in range(n):
        x = 3.9 * x * (1.0 - x)
    return x


LOGISTIC_CHECK = logistic_chain(1000)  # deterministic: the same value on every IEEE-754 machine


def python_loop(n: int = PYTHON_LOOP_ITERATIONS) -> int:
    s = 0
    for i in range(n):
        s += i
    return s


def _best(fn: Callable[[int], object], arg: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(arg)
        best = min(best, time.perf_counter() - t0)
    return best


class Basis(Enum):
    """Which calibration a benchmark's figures are divided by."""

    PYTHON = "python_loop_s"
    NUMBA = "numba_kernel_s"


@dataclass(frozen=True)
class Calibration:
    python_loop_s: float
    numba_kernel_s: float
    python_loop_s_after: float | None = None
    numba_kernel_s_after: float | None = None

    @classmethod
    def measure(cls, repeats: int = 1) -> Calibration:
        py = _best(python_loop, PYTHON_LOOP_ITERATIONS, repeats)
        nb = _best(logistic_chain, NUMBA_KERNEL_ITERATIONS, max(5, repeats))
        return cls(py, nb)

    def again(self, repeats: int = 1) -> Calibration:
        """The same calibration with a second measurement taken now (after the benchmark's work)."""
        later = Calibration.measure(repeats)
        return Calibration(self.python_loop_s, self.numba_kernel_s, later.python_loop_s, later.numba_kernel_s)

    def seconds(self, basis: Basis) -> float:
        """Mean of the before/after measurements of ``basis``."""
        before = float(getattr(self, basis.value))
        after = getattr(self, basis.value + "_after")
        return before if after is None else 0.5 * (before + float(after))

    def rate(self, per_s: float, basis: Basis) -> float:
        """A rate per wall second as a rate per calibration-second."""
        return per_s * self.seconds(basis)

    def duration(self, wall_s: float, basis: Basis) -> float:
        """A wall time in calibration loops."""
        return wall_s / self.seconds(basis)

    def as_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "python_loop_s": round(self.seconds(Basis.PYTHON), 3),
            "numba_kernel_s": round(self.seconds(Basis.NUMBA), 4),
            "python_loop": f"{PYTHON_LOOP_ITERATIONS} x s += i",
            "numba_kernel": f"{NUMBA_KERNEL_ITERATIONS} x logistic map (one core)",
            "reference": REFERENCE,
            "cpus": os.cpu_count(),
            "loadavg_1min": round(os.getloadavg()[0], 2),
        }
        if self.python_loop_s_after is not None and self.numba_kernel_s_after is not None:
            out["python_loop_s_before_after"] = [round(self.python_loop_s, 3), round(self.python_loop_s_after, 3)]
            out["numba_kernel_s_before_after"] = [round(self.numba_kernel_s, 4), round(self.numba_kernel_s_after, 4)]
        return out

    def line(self) -> str:
        """One human line for a benchmark's output."""
        return (f"calibration: pure-Python loop {self.seconds(Basis.PYTHON):.2f} s, numba kernel "
                f"{self.seconds(Basis.NUMBA):.3f} s (load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus)")


def normalised(cal: Calibration, basis: Basis, rates: dict[str, float] | None = None,
               durations: dict[str, float] | None = None, shares: dict[str, float] | None = None) -> dict[str, object]:
    """The JSON block a benchmark adds to its last line: the calibration and its figures in calibration units.

    ``rates`` (per wall second) become ``<key>_per_cal_s``; ``durations`` (wall seconds) ``<key>_cal``; ``shares``
    (fraction of a core) ``<key>_per_cal_s`` too (core-seconds per second / calibration seconds)."""
    t = cal.seconds(basis)
    figures: dict[str, float] = {}
    for k, v in (rates or {}).items():
        figures[f"{k}_per_cal_s"] = round(v * t, 4 if v * t < 100 else 1)
    for k, v in (durations or {}).items():
        figures[f"{k}_cal"] = round(v / t, 3)
    for k, v in (shares or {}).items():
        figures[f"{k}_per_cal_s"] = round(v / t, 5)
    return {"calibration": cal.as_dict(), "calibration_basis": basis.value, "normalised": figures}


def main() -> int:
    cal = Calibration.measure()
    print(cal.line())
    print(json.dumps({"benchmark": "calibration", "calibration": cal.as_dict()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
