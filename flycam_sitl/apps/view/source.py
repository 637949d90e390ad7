"""What the live view shows, sampled from the fleet's shared memory (truth + status) and the Zenoh bus.

:class:`FleetSource` attaches to the truth block by name and re-attaches when the fleet restarts (the sim clock
stands still for STALE_S wall seconds or jumps back, or the block disappears). :class:`Formation` turns the target
state received over Zenoh into the slots g_i and every vehicle's formation error (vehicle i flies slot i, as in
``fly``). :func:`build_frame` makes one :class:`Frame`, the JSON object streamed to the page.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from flycam_sitl.apps.sitl.status import MODES, Col, Status, StatusReader
from flycam_sitl.apps.sitl.truth import TruthReader
from flycam_sitl.core import so3
from flycam_sitl.core.state import SL_R, SL_V, SL_X

STALE_S = 2.0  # wall seconds without the sim clock moving: the fleet stopped


@dataclass(frozen=True)
class Snapshot:
    t: float
    rows: np.ndarray  # (B, 23) core state rows, positions in the fleet frame
    status: Status | None


class FleetSource:
    def __init__(self, truth_name: str) -> None:
        self.name = truth_name
        self.session = 0  # how many fleets were attached (a stalled fleet that moves on again is the same one)
        self._block: tuple[int, int] | None = None  # identity of the attached fleet's truth block
        self.state = "waiting"  # waiting | live | stale
        self._truth: TruthReader | None = None
        self._status: StatusReader | None = None
        self._last_t = -1.0
        self._last_move = 0.0

    def _attach(self) -> bool:
        try:
            truth = TruthReader(self.name, timeout=0.0)
        except FileNotFoundError:
            return False
        if truth.n <= 0:
            truth.close()
            return False
        self._truth = truth
        try:
            self._status = StatusReader(self.name)
        except FileNotFoundError:
            self._status = None
        block = _identity(truth)
        if block is None or block != self._block:  # a new fleet; the same block again: a fleet that had stalled
            self.session += 1
            self._last_t = -1.0
        self._block = block
        self._last_move = time.monotonic()
        return True

    def _detach(self) -> None:
        for r in (self._truth, self._status):
            if r is not None:
                r.close()
        self._truth = self._status = None

    def poll(self) -> Snapshot | None:
        """The newest snapshot, or None while no running fleet is attached."""
        if self._truth is None and not self._attach():
            self.state = "waiting"
            return None
        assert self._truth is not None
        try:
            t, rows, _spawn = self._truth.read()
        except TimeoutError:
            return None
        now = time.monotonic()
        if t < self._last_t - 1e-9:  # a new fleet under the same name: start again
            self._detach()
            self._block = None
            return self.poll()
        if t > self._last_t:
            self._last_t, self._last_move = t, now
        elif now - self._last_move > STALE_S:
            self._detach()
            self.state = "stale"
            return None
        status = self._read_status(len(rows))
        self.state = "live"
        return Snapshot(t, rows, status)

    def _read_status(self, n: int) -> Status | None:
        if self._status is not None and self._status.n != n:  # opened while the writer was setting it up
            self._status.close()
            self._status = None
        if self._status is None:
            try:
                self._status = StatusReader(self.name)
            except FileNotFoundError:
                return None
        status = self._status.read()
        return status if status is not None and len(status.rows) == n else None

    def close(self) -> None:
        self._detach()


class Formation:
    """Slots and formation errors from the target state (position, attitude) and the mission's offsets."""

    def __init__(self, offsets: np.ndarray) -> None:
        self.offsets = np.asarray(offsets, dtype=np.float64)

    def slots(self, target_x: np.ndarray, target_yaw: float) -> np.ndarray:
        """(N, 3) goals g_i = x_t + R_t x_f of a target at ``target_x`` heading ``target_yaw`` (rad)."""
        r_t = so3.rot_z(float(target_yaw))
        out: np.ndarray = np.asarray(target_x, dtype=np.float64)[None] + self.offsets @ r_t.T
        return out

    @staticmethod
    def errors(x: np.ndarray, slots: np.ndarray) -> np.ndarray:
        """|x_i - g_i| for the vehicles that have a slot (the first min(B, N))."""
        k = min(len(x), len(slots))
        out: np.ndarray = np.linalg.norm(x[:k] - slots[:k], axis=1)
        return out


@dataclass
class TargetView:
    north: float
    east: float
    yaw_deg: float
    length: float
    width: float
    t_mission: float | None  # seconds since the target started (None before)


@dataclass
class Frame:
    """One update of the page (columns: one entry per vehicle)."""

    seq: int
    state: str
    session: int
    t: float = 0.0
    n: int = 0
    north: list[float] = field(default_factory=list)
    east: list[float] = field(default_factory=list)
    alt: list[float] = field(default_factory=list)
    yaw: list[int] = field(default_factory=list)  # degrees
    speed: list[float] = field(default_factory=list)
    mode: list[int] = field(default_factory=list)  # index into modes
    armed: list[int] = field(default_factory=list)
    battery: list[int] = field(default_factory=list)
    failsafe: list[int] = field(default_factory=list)
    link_age: list[float] = field(default_factory=list)  # s since a client was heard (-1: never)
    modes: list[str] = field(default_factory=lambda: [m.name for m in MODES])
    target: TargetView | None = None
    slots: list[list[float]] | None = None  # (N, 2) north, east
    error: list[float] | None = None  # formation error of vehicles 0 .. N-1 (m)
    agents: int = 0

    def to_json(self) -> bytes:
        # a shallow dict: dataclasses.asdict would deep-copy every column (1000 vehicles: most of the cost)
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["target"] = asdict(self.target) if self.target is not None else None
        return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()


def _r(a: np.ndarray, digits: int) -> list[float]:
    out: list[float] = (np.round(a, digits) + 0.0).tolist()  # + 0.0: no "-0.0"
    return out


def vehicle_columns(frame: Frame, snap: Snapshot) -> None:
    rows = snap.rows
    x = rows[:, SL_X]
    r = rows[:, SL_R].reshape(-1, 3, 3)
    frame.t, frame.n = round(snap.t, 3), len(rows)
    frame.north, frame.east, frame.alt = _r(x[:, 0], 2), _r(x[:, 1], 2), _r(-x[:, 2], 2)
    frame.yaw = np.round(np.degrees(np.arctan2(r[:, 1, 0], r[:, 0, 0]))).astype(int).tolist()
    frame.speed = _r(np.linalg.norm(rows[:, SL_V], axis=1), 2)
    st = snap.status
    if st is not None:
        s = st.rows
        frame.mode = s[:, Col.MODE].astype(int).tolist()
        frame.armed = s[:, Col.ARMED].astype(int).tolist()
        frame.battery = s[:, Col.BATTERY].astype(int).tolist()
        frame.failsafe = s[:, Col.FAILSAFE].astype(int).tolist()
        frame.link_age = _r(s[:, Col.LINK_AGE], 1)


def _identity(truth: TruthReader) -> tuple[int, int] | None:
    """(device, inode) of the truth block: a restarted fleet creates a new block under the same name, a fleet whose
    clock stood still for a while (a loaded machine) keeps its own. None where the block has no file descriptor."""
    fd = getattr(truth.shm, "_fd", -1)
    if fd < 0:
        return None
    try:
        st = os.fstat(fd)
    except OSError:
        return None
    return st.st_dev, st.st_ino
