"""Vehicle status beside the ground truth, over POSIX shared memory ``<truth name>_status`` (for the live view).

The truth block (truth.py) carries the physical state only. This block adds what a ground station would show, taken
from the fleet's own vehicle objects (never from MAVLink): flight mode, armed, battery, failsafe, landed state and the
link health (wall seconds since a client was last heard on any of the vehicle's links; -1 if none ever was).
Layout (float64 words): [seq, t_sim, B, wall_time] then B rows of COLUMNS; ``seq`` is a seqlock like truth.py's.
Written from the fleet loop by a fleet observer at 10 Hz of sim time (:func:`attach`).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory
from typing import TYPE_CHECKING

import numpy as np

from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.apps.sitl.truth import create_block, release_block

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.fleet import Fleet

HEADER = 4
MODES: tuple[FlightMode, ...] = tuple(FlightMode)  # mode column = index into this tuple
STATUS_PERIOD_S = 0.1  # sim seconds between writes


class Col(enum.IntEnum):
    MODE = 0
    ARMED = 1
    BATTERY = 2
    FAILSAFE = 3
    LANDED = 4
    LINK_AGE = 5


COLUMNS = len(Col)


def block_name(truth_name: str) -> str:
    return f"{truth_name}_status"


def _size(n: int) -> int:
    return 8 * (HEADER + n * COLUMNS)


@dataclass(frozen=True)
class Status:
    t: float  # sim time of the write
    wall: float  # unix time of the write
    rows: np.ndarray  # (B, COLUMNS)

    def modes(self) -> list[str]:
        return [MODES[int(m)].name if 0 <= int(m) < len(MODES) else "?" for m in self.rows[:, Col.MODE]]


class StatusWriter:
    def __init__(self, truth_name: str, n: int) -> None:
        self.shm = create_block(block_name(truth_name), _size(n))
        self.buf = np.ndarray((_size(n) // 8,), dtype=np.float64, buffer=self.shm.buf)
        self.buf[:] = 0.0
        self.buf[2] = n
        self.n = n
        self._rows = self.buf[HEADER:].reshape(n, COLUMNS)
        self._scratch = np.zeros((n, COLUMNS))

    def write(self, t: float, fleet: Fleet) -> None:
        now = time.monotonic()
        r = self._scratch
        index = {m: i for i, m in enumerate(MODES)}
        for i, v in enumerate(fleet.vehicles):
            seen = [s for link in v.links for s in link.remotes.values()]
            r[i] = (index[v.mode], v.armed, v.battery_remaining, v.failsafe, v.landed_state,
                    now - max(seen) if seen else -1.0)  # fmt: skip
        b = self.buf
        b[0] += 1.0
        b[1] = t
        b[3] = time.time()
        self._rows[:] = r
        b[0] += 1.0

    def close(self) -> None:
        del self._rows
        del self.buf
        release_block(self.shm)


class StatusReader:
    """Attach to a fleet's status block; raises FileNotFoundError if it does not exist (yet)."""

    def __init__(self, truth_name: str) -> None:
        self.shm = shared_memory.SharedMemory(name=block_name(truth_name))
        try:  # the writer owns the block
            resource_tracker.unregister(self.shm._name, "shared_memory")  # type: ignore[attr-defined]
        except Exception:  # noqa: BLE001
            pass
        self.buf = np.ndarray((self.shm.size // 8,), dtype=np.float64, buffer=self.shm.buf)
        self.n = int(self.buf[2])

    def read(self) -> Status | None:
        n = self.n
        for _ in range(100):
            s0 = self.buf[0]
            if int(s0) % 2 == 0:
                t, wall = float(self.buf[1]), float(self.buf[3])
                rows = self.buf[HEADER : HEADER + n * COLUMNS].copy().reshape(n, COLUMNS)
                if self.buf[0] == s0:
                    return Status(t, wall, rows)
            time.sleep(0.0002)
        return None

    def close(self) -> None:
        del self.buf
        self.shm.close()


def attach(fleet: Fleet) -> StatusWriter | None:
    """Publish ``fleet``'s status next to its truth block (no-op without ``truth_shm``); the caller closes it."""
    name = fleet.config.truth_shm
    if not name:
        return None
    writer = StatusWriter(name, fleet.n)
    fleet.add_observer(writer.write, every_frames=max(1, round(STATUS_PERIOD_S / fleet.frame_dt)))
    writer.write(fleet.t, fleet)
    return writer
