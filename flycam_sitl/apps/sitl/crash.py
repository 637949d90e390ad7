"""Crash detection over the fleet arrays, once per frame and vectorized (the core kernel only knows ground contact).

A vehicle crashes when it touches the ground (its landed flag goes from 0 to 1 in a frame) descending faster than
CRASH_DESCENT_MPS or tilted more than CRASH_TILT_DEG at the start of that frame. The kernel levels a vehicle and
zeroes its velocity on contact, so both are read from the state before the frame's physics.
"""

from __future__ import annotations

import math

import numpy as np

from flycam_sitl.core.state import S_LANDED

CRASH_DESCENT_MPS = 2.0  # m/s down at touchdown
CRASH_TILT_DEG = 60.0  # deg from level at touchdown
_I_VZ = 5  # state column of the NED down velocity
_I_R22 = 14  # state column of R[2, 2] = cos(tilt)


class CrashDetector:
    def __init__(self, n: int) -> None:
        self.was_landed = np.ones(n, dtype=bool)
        self.prev_vz = np.zeros(n)
        self.prev_cos_tilt = np.ones(n)
        self.count = np.zeros(n, dtype=np.int64)  # crashes per vehicle since the fleet started
        self._cos_limit = math.cos(math.radians(CRASH_TILT_DEG))

    def before(self, data: np.ndarray) -> None:
        """Remember descent speed and tilt before the frame's physics (data: (B, STATE_SIZE) state rows)."""
        np.copyto(self.prev_vz, data[:, _I_VZ])
        np.copyto(self.prev_cos_tilt, data[:, _I_R22])

    def after(self, data: np.ndarray) -> list[tuple[int, float, float]]:
        """Vehicles that crashed in this frame, as (index, descent m/s, tilt deg); counts them."""
        landed = data[:, S_LANDED] > 0.5
        touch = landed & ~self.was_landed
        self.was_landed = landed
        if not touch.any():
            return []
        hit = touch & ((self.prev_vz > CRASH_DESCENT_MPS) | (self.prev_cos_tilt < self._cos_limit))
        out = []
        for b in np.flatnonzero(hit).tolist():
            self.count[b] += 1
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(self.prev_cos_tilt[b])))))
            out.append((b, float(self.prev_vz[b]), tilt))
        return out

    def reset(self, b: int) -> None:
        """Vehicle b was put back on the ground (reboot): no touchdown pending."""
        self.was_landed[b] = True
