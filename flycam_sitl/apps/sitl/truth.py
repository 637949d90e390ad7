"""Ground truth of a running fleet over POSIX shared memory (for metrics in another process).

Block layout (little-endian float64 words): [seq, t_sim, B, sysid_base] then B rows of the core state (23 values:
x, v, R, omega, rotor, landed) with x in the *fleet* frame (NED, origin at --home; each vehicle's MAVLink LOCAL_NED
origin is its spawn point, see docs/mavlink.md), then B rows of spawn offsets (3 values), then B crash counts
(apps/sitl/crash.py). ``seq`` is odd while the
writer updates the block (seqlock); readers retry until they see the same even ``seq`` before and after copying.
Row i is vehicle i; ``TruthReader.sysid(i)`` / ``block(i)`` name it as MAVLink does (adapters/mavlink/addressing.py;
a block written before sysid_base was stored reads as sysid_base 1).

A fleet over K worker processes (``sitl --processes K``, multi.py) has one block of all B rows: the parent creates it
with a trailer of K part seqlocks (shm_parts.py), worker k writes its rows under its own; ``read()`` stitches rows of
one sim time (waiting up to SAME_T_WAIT_S for the workers to meet; else the earliest of their times is returned).
"""

from __future__ import annotations

import time
from multiprocessing import shared_memory

import numpy as np

from flycam_sitl.adapters.mavlink.addressing import block_of, sysid_of
from flycam_sitl.apps.sitl import shm_parts
from flycam_sitl.core.state import STATE_SIZE

HEADER = 4
SAME_T_WAIT_S = 0.1  # wall s a read of a multi-process block waits for every worker's rows of one sim time


def _size(n: int) -> int:
    return 8 * (HEADER + n * STATE_SIZE + n * 3 + n)


def create_block(name: str, size: int) -> shared_memory.SharedMemory:
    """A new shared-memory block ``name`` (a stale block of that name, left by a killed writer, is replaced)."""
    try:
        old = shared_memory.SharedMemory(name=name)
        old.close()
        old.unlink()
    except FileNotFoundError:
        pass
    return shared_memory.SharedMemory(name=name, create=True, size=size)


def release_block(shm: shared_memory.SharedMemory) -> None:
    """Close and unlink a block this process created."""
    shm.close()
    try:
        shm.unlink()
    except FileNotFoundError:
        pass


class TruthWriter:
    """The block of n vehicles; with ``parts`` ((first, n) per worker) the workers write the rows (TruthPart)."""

    def __init__(self, name: str, n: int, spawn: np.ndarray, sysid_base: int = 1,
                 parts: tuple[tuple[int, int], ...] = ()) -> None:  # fmt: skip
        words = _size(n) // 8 + shm_parts.trailer_words(parts)
        self.shm = create_block(name, 8 * words)
        self.buf = np.ndarray((words,), dtype=np.float64, buffer=self.shm.buf)
        self.n = n
        self.buf[:] = 0.0
        shm_parts.write_trailer(self.buf, _size(n) // 8, parts)
        self.buf[3] = sysid_base  # before B: a reader waits for B != 0
        self.buf[2] = n
        self.buf[HEADER + n * STATE_SIZE : HEADER + n * STATE_SIZE + 3 * n] = spawn.reshape(-1)
        self._rows = self.buf[HEADER : HEADER + n * STATE_SIZE].reshape(n, STATE_SIZE)
        self._crashes = self.buf[HEADER + n * STATE_SIZE + 3 * n :]
        self._spawn = spawn

    def write(self, t: float, data: np.ndarray, crashes: np.ndarray | None = None) -> None:
        b = self.buf
        b[0] += 1.0
        b[1] = t
        self._rows[:] = data
        self._rows[:, 0:3] += self._spawn
        if crashes is not None:
            self._crashes[:] = crashes
        b[0] += 1.0

    def close(self) -> None:
        del self._rows
        del self._crashes
        del self.buf
        release_block(self.shm)


class TruthPart:
    """Worker ``k``'s rows of a parent's block ``name`` (sitl --processes); ``spawn`` = its vehicles' (n_k, 3)."""

    def __init__(self, name: str, k: int, spawn: np.ndarray) -> None:
        self.shm = shm_parts.attach(name)
        self.buf = np.ndarray((self.shm.size // 8,), dtype=np.float64, buffer=self.shm.buf)
        n = int(self.buf[2])
        self.slot_at = _size(n) // 8  # where the part seqlocks start
        self.slot = shm_parts.PartSlot(self.buf, self.slot_at, k)
        f, m = self.slot.first, self.slot.n
        if spawn.shape != (m, 3):
            raise ValueError(f"part {k} has {m} vehicles, got {spawn.shape[0]} spawn points")
        self._rows = self.buf[HEADER + f * STATE_SIZE : HEADER + (f + m) * STATE_SIZE].reshape(m, STATE_SIZE)
        start = HEADER + n * STATE_SIZE + 3 * n
        self._crashes = self.buf[start + f : start + f + m]
        self._spawn = spawn

    def write(self, t: float, data: np.ndarray, crashes: np.ndarray | None = None) -> None:
        self.slot.begin()
        self._rows[:] = data
        self._rows[:, 0:3] += self._spawn
        if crashes is not None:
            self._crashes[:] = crashes
        self.slot.end(t)

    def close(self) -> None:
        del self._rows, self._crashes
        self.slot.release()
        del self.buf
        self.shm.close()


class TruthReader:
    """Attach to a fleet's truth block by name; ``read()`` -> (t_sim, (B, 23) state copy, (B, 3) spawn)."""

    def __init__(self, name: str, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.shm = shm_parts.attach(name)  # the writer owns the block
                break
            except FileNotFoundError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        words = self.shm.size // 8
        self.buf = np.ndarray((words,), dtype=np.float64, buffer=self.shm.buf)
        deadline = time.monotonic() + timeout
        while self.buf[2] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        self.n = int(self.buf[2])
        self.sysid_base = int(self.buf[3]) or 1
        self._at = _size(self.n) // 8
        self.parts = shm_parts.parts_of(self.buf, self._at)  # [] : one writer

    def sysid(self, i: int) -> int:
        """MAVLink system id of row i (the fleet's rule)."""
        return sysid_of(i, self.sysid_base)

    def block(self, i: int) -> int:
        """MAVLink network (block) of row i: its GCS port is the fleet's gcs_port + block."""
        return block_of(i)

    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        n = self.n
        if self.parts:
            got = shm_parts.read_parts(self.buf, self._at, self._copy, same_t_within=SAME_T_WAIT_S)
            if got is None:
                raise TimeoutError("truth block kept changing")
            spawn = self.buf[HEADER + n * STATE_SIZE : HEADER + n * STATE_SIZE + 3 * n].copy().reshape(n, 3)
            return got.t, np.concatenate(got.rows), spawn
        for _ in range(1000):
            s0 = self.buf[0]
            if int(s0) % 2 == 0:
                t = float(self.buf[1])
                rows = self.buf[HEADER : HEADER + n * STATE_SIZE].copy().reshape(n, STATE_SIZE)
                if self.buf[0] == s0:
                    spawn = self.buf[HEADER + n * STATE_SIZE : HEADER + n * STATE_SIZE + 3 * n].copy().reshape(n, 3)
                    return t, rows, spawn
            time.sleep(0.0002)
        raise TimeoutError("truth block kept changing")

    def _copy(self, first: int, n: int) -> np.ndarray:
        return self.buf[HEADER + first * STATE_SIZE : HEADER + (first + n) * STATE_SIZE].copy().reshape(n, STATE_SIZE)

    def crashes(self) -> list[int]:
        """Crashes per vehicle since the fleet started (0 for a writer without the counters)."""
        n = self.n
        start = HEADER + n * STATE_SIZE + 3 * n
        if self.buf.size < start + n:
            return [0] * n
        return [int(c) for c in self.buf[start : start + n]]

    def close(self) -> None:
        del self.buf
        self.shm.close()
