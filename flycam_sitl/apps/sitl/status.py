"""Vehicle status beside the ground truth, over POSIX shared memory ``<truth name>_status`` (for the live view).

The truth block (truth.py) carries the physical state only. This block adds what a ground station would show, taken
from the fleet's own vehicle objects (never from MAVLink): flight mode, armed, battery, failsafe, landed state and the
link health (wall seconds since a client was last heard on any of the vehicle's links; -1 if none ever was).
Layout (float64 words): [seq, t_sim, B, wall_time] then B rows of COLUMNS; ``seq`` is a seqlock like truth.py's.
Written from the fleet loop by a fleet observer at 10 Hz of sim time (:func:`attach`). A fleet over K worker
processes has one block of all B rows with K part seqlocks after them (shm_parts.py, as truth.py): worker k writes
its rows (:class:`StatusPart`), a reader stitches them.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flycam_sitl.adapters.mavlink.copter_modes import CopterMode
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.apps.sitl import shm_parts
from flycam_sitl.apps.sitl.truth import create_block, release_block

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.fleet import Fleet

HEADER = 4
#: mode column = index into this tuple: PX4's modes, then ArduCopter's (a fleet may mix them)
MODES: tuple[enum.Enum, ...] = (*FlightMode, *CopterMode)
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


_MODE_INDEX = {m: i for i, m in enumerate(MODES)}


def _fill(r: np.ndarray, fleet: Fleet) -> None:
    """The status rows of ``fleet``'s vehicles into ``r`` (n, COLUMNS)."""
    now = time.monotonic()
    for i, v in enumerate(fleet.vehicles):
        seen = [s for link in v.links for s in link.remotes.values()]
        r[i] = (_MODE_INDEX[v.mode], v.armed, v.battery_remaining, v.failsafe, v.landed_state,
                now - max(seen) if seen else -1.0)  # fmt: skip


class StatusWriter:
    """The block of n vehicles; with ``parts`` ((first, n) per worker) the workers write the rows (StatusPart)."""

    def __init__(self, truth_name: str, n: int, parts: tuple[tuple[int, int], ...] = ()) -> None:
        words = _size(n) // 8 + shm_parts.trailer_words(parts)
        self.shm = create_block(block_name(truth_name), 8 * words)
        self.buf = np.ndarray((words,), dtype=np.float64, buffer=self.shm.buf)
        self.buf[:] = 0.0
        self.buf[2] = n
        shm_parts.write_trailer(self.buf, _size(n) // 8, parts)
        self.n = n
        self._rows = self.buf[HEADER : HEADER + n * COLUMNS].reshape(n, COLUMNS)
        self._scratch = np.zeros((n, COLUMNS))

    def write(self, t: float, fleet: Fleet) -> None:
        r = self._scratch
        _fill(r, fleet)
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


class StatusPart:
    """Worker ``k``'s rows of the parent's status block beside truth block ``truth_name`` (sitl --processes)."""

    def __init__(self, truth_name: str, k: int) -> None:
        self.shm = shm_parts.attach(block_name(truth_name))
        self.buf = np.ndarray((self.shm.size // 8,), dtype=np.float64, buffer=self.shm.buf)
        self.slot = shm_parts.PartSlot(self.buf, _size(int(self.buf[2])) // 8, k)
        f, m = self.slot.first, self.slot.n
        self._rows = self.buf[HEADER + f * COLUMNS : HEADER + (f + m) * COLUMNS].reshape(m, COLUMNS)
        self._scratch = np.zeros((m, COLUMNS))

    def write(self, t: float, fleet: Fleet) -> None:
        _fill(self._scratch, fleet)
        self.slot.begin()
        self._rows[:] = self._scratch
        self.slot.end(t)

    def close(self) -> None:
        del self._rows
        self.slot.release()
        del self.buf
        self.shm.close()


class StatusReader:
    """Attach to a fleet's status block; raises FileNotFoundError if it does not exist (yet)."""

    def __init__(self, truth_name: str) -> None:
        self.shm = shm_parts.attach(block_name(truth_name))  # the writer owns the block
        self.buf = np.ndarray((self.shm.size // 8,), dtype=np.float64, buffer=self.shm.buf)
        self.n = int(self.buf[2])
        self._at = _size(self.n) // 8
        self.parts = shm_parts.parts_of(self.buf, self._at)  # [] : one writer

    def read(self) -> Status | None:
        n = self.n
        if self.parts:
            got = shm_parts.read_parts(self.buf, self._at, self._copy, tries=100)
            return None if got is None else Status(got.t, got.wall, np.concatenate(got.rows))
        for _ in range(100):
            s0 = self.buf[0]
            if int(s0) % 2 == 0:
                t, wall = float(self.buf[1]), float(self.buf[3])
                rows = self.buf[HEADER : HEADER + n * COLUMNS].copy().reshape(n, COLUMNS)
                if self.buf[0] == s0:
                    return Status(t, wall, rows)
            time.sleep(0.0002)
        return None

    def _copy(self, first: int, n: int) -> np.ndarray:
        return self.buf[HEADER + first * COLUMNS : HEADER + (first + n) * COLUMNS].copy().reshape(n, COLUMNS)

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
