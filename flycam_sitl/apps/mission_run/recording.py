"""What ``fly`` records of a flight: ground truth sampled every dk of sim time, with the wall clock of each sample."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Recording:
    """Ground truth sampled every dk of sim time (kept on the runner so that an interrupted run still has it)."""

    ts: list[float] = field(default_factory=list)  # sim time
    walls: list[float] = field(default_factory=list)  # time.time() of each sample (maps tlog stamps to sim time)
    xs: list[np.ndarray] = field(default_factory=list)
    Rs: list[np.ndarray] = field(default_factory=list)  # noqa: N815
    t0: float | None = None  # sim time at which the target started
    wall0: float = field(default_factory=time.monotonic)
    started_wall: float | None = None
    crashes: list[int] | None = None  # per vehicle, read at the end of the recording (apps/sitl/crash.py)

    def mission_t(self, wall: float) -> float | None:
        """Mission time at wall time ``wall`` (time.time()), from the samples; None before the target started."""
        if self.t0 is None or not self.ts:
            return None
        t = float(np.interp(wall, self.walls, self.ts)) - self.t0
        return round(t, 3) if t >= 0 else None
