"""Several writers on one shared-memory block (``sitl --processes K``): a trailer of per-writer seqlocks.

A block written by one process (truth.py, status.py) has one seqlock in its header. When K worker processes each
write the rows of their own vehicles into the same block, each has its own seqlock, sim time and wall time in a
trailer after the block's ordinary words: ``[K, then K x (seq, t, first, n, wall)]`` (float64 words). The parent
creates the block and the trailer; worker k writes rows first_k .. first_k + n_k - 1 between two increments of its
own ``seq`` and never touches the header's. A reader that sees K > 0 copies each part's rows under that part's
seqlock and stitches them. A block with one writer has no trailer: its layout is the one-process layout.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory
from typing import TypeVar

import numpy as np

PART_WORDS = 5
SEQ, T, FIRST, COUNT, WALL = range(PART_WORDS)
R = TypeVar("R")


def trailer_words(parts: Sequence[tuple[int, int]]) -> int:
    """Words of the trailer of these (first, n) parts (0 for a block of one writer)."""
    return 1 + PART_WORDS * len(parts) if parts else 0


def write_trailer(buf: np.ndarray, at: int, parts: Sequence[tuple[int, int]]) -> None:
    if not parts:
        return
    buf[at] = len(parts)
    for k, (first, n) in enumerate(parts):
        o = at + 1 + PART_WORDS * k
        buf[o + FIRST], buf[o + COUNT] = first, n


def parts_of(buf: np.ndarray, at: int) -> list[tuple[int, int]]:
    """The (first, n) parts of a block whose ordinary words end at ``at`` ([] for a block of one writer)."""
    if buf.size <= at:
        return []
    k = int(buf[at])
    return [(int(buf[at + 1 + PART_WORDS * j + FIRST]), int(buf[at + 1 + PART_WORDS * j + COUNT])) for j in range(k)]


def attach(name: str) -> shared_memory.SharedMemory:
    """Open an existing block without making this process's resource tracker its owner (the creator unlinks it)."""
    shm = shared_memory.SharedMemory(name=name)
    try:
        resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001
        pass
    return shm


class PartSlot:
    """Worker k's seqlock in the trailer: ``begin()``, write rows first .. first + n - 1, ``end(t)``."""

    def __init__(self, buf: np.ndarray, at: int, k: int) -> None:
        parts = parts_of(buf, at)
        if not 0 <= k < len(parts):
            raise ValueError(f"part {k}: the block has {len(parts)} parts")
        self.first, self.n = parts[k]
        self._w = buf[at + 1 + PART_WORDS * k : at + 1 + PART_WORDS * (k + 1)]

    def begin(self) -> None:
        self._w[SEQ] += 1.0

    def end(self, t: float) -> None:
        self._w[T] = t
        self._w[WALL] = time.time()
        self._w[SEQ] += 1.0

    def release(self) -> None:
        del self._w


@dataclass(frozen=True)
class Stitched:
    """What a reader got from every part: the earliest sim time, the latest wall time and the parts' copies."""

    t: float
    wall: float
    rows: list[np.ndarray]
    same_t: bool = True  # every part was at sim time t


def read_parts(buf: np.ndarray, at: int, copy: Callable[[int, int], np.ndarray], tries: int = 1000,
               same_t_within: float = 0.0) -> Stitched | None:  # fmt: skip
    """Each part's ``copy(first, n)`` taken under its seqlock (None if a part kept changing for ``tries`` tries).

    With ``same_t_within`` > 0, reads again for up to that many wall seconds until every part is at the same sim
    time (the workers write each frame within a fraction of a frame of each other), then gives the last read."""
    deadline = time.monotonic() + same_t_within
    while True:
        got = _read_once(buf, at, copy, tries)
        if got is None or got.same_t or time.monotonic() >= deadline:
            return got
        time.sleep(0.0002)


def _read_once(buf: np.ndarray, at: int, copy: Callable[[int, int], np.ndarray], tries: int) -> Stitched | None:
    t_min, t_max, wall, out = np.inf, -np.inf, 0.0, []
    for k, (first, n) in enumerate(parts_of(buf, at)):
        w = at + 1 + PART_WORDS * k
        for _ in range(tries):
            s0 = buf[w + SEQ]
            if int(s0) % 2 == 0:
                t, wk, rows = float(buf[w + T]), float(buf[w + WALL]), copy(first, n)
                if buf[w + SEQ] == s0:
                    break
            time.sleep(0.0002)
        else:
            return None
        t_min, t_max, wall = min(t_min, t), max(t_max, t), max(wall, wk)
        out.append(rows)
    return Stitched(float(t_min), wall, out, bool(t_min == t_max))


class Pacer:
    """Keeps worker k's sim clock within ``slack`` s of the slowest worker's (a fleet observer, every frame).

    Each worker paces itself against the wall clock; when one falls behind (an overloaded core), the others wait for
    it here, still serving their sockets through ``poll``, so the whole fleet slows down together as one process
    does. A worker whose clock has not moved for ``stalled`` s of wall time (it died: the parent stops the fleet) is
    no longer waited for."""

    def __init__(self, buf: np.ndarray, at: int, k: int, poll: Callable[[float], None], slack: float,
                 stalled: float = 1.0) -> None:  # fmt: skip
        self._t = buf[at + 1 + T : at + 1 + PART_WORDS * len(parts_of(buf, at)) : PART_WORDS]
        self._others = [j for j in range(self._t.size) if j != k]
        self._poll, self.slack, self.stalled = poll, slack, stalled
        self.waited = 0.0  # wall seconds spent waiting for other workers

    def __call__(self, t: float, fleet: object) -> None:
        if not self._others:
            return
        t0 = last_move = time.monotonic()
        seen = self._t[self._others].copy()
        while float(self._t[self._others].min()) < t - self.slack:
            now = time.monotonic()
            moved = self._t[self._others]
            if np.any(moved != seen):
                seen, last_move = moved.copy(), now
            elif now - last_move > self.stalled:
                break
            self._poll(0.0005)
        self.waited += time.monotonic() - t0

    def release(self) -> None:
        del self._t
