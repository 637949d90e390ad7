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
    t0: float | None = None  # sim time at which the target started (as it says now: it moves with its clock)
    t0s: list[float] = field(default_factory=list)  # t0 when each sample was taken (NaN before the start)
    since_restart: int | None = None  # first sample of a restarted SITL fleet, until the target's start moved

    def move_t0(self, t0: float) -> None:
        """The target moved its start: from now on, and for the samples since the SITL's last restart if this is
        the first move since (the target's clock jumped onto the new fleet's UTC at its first stamps, before fly
        heard of the move)."""
        self.t0 = t0
        for k in range(len(self.t0s) if self.since_restart is None else self.since_restart, len(self.t0s)):
            if self.t0s[k] == self.t0s[k]:  # not NaN: taken after the start
                self.t0s[k] = t0
        self.since_restart = None
    wall0: float = field(default_factory=time.monotonic)
    started_wall: float | None = None
    crashes: list[int] | None = None  # per vehicle, read at the end of the recording (apps/sitl/crash.py)

    def mission_t(self, wall: float) -> float | None:
        """Mission time at wall time ``wall`` (time.time()), from the samples; None before the target started."""
        if self.t0 is None or not self.ts:
            return None
        t = float(np.interp(wall, self.walls, self.ts)) - self.t0
        return round(t, 3) if t >= 0 else None
