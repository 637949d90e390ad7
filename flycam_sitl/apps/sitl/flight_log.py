"""The flight log every vehicle keeps, as PX4 always has one (its logger writes a ULog from boot): held in memory,
bounded, and served by log download (capabilities/logs.py) as a .tlog (MAVProxy's format: every frame after a
big-endian uint64 time stamp in microseconds, read by pymavlink's ``mavutil.mavlink_connection(path)``).

What it records: the vehicle's reported estimate at ``RATE_HZ`` (GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE,
taken from the fleet's telemetry snapshot of that frame, one numpy write for the whole fleet), and, as they happen,
its HEARTBEAT on every change of mode, arming, failsafe or health and its STATUSTEXTs. It is a ring: each vehicle
keeps its newest ``minutes`` of samples (``FleetConfig.flight_log_min``, ``--flight-log MINUTES``, default 60; 0 = no
log), shortened so that the whole fleet holds at most ``FLEET_BUDGET`` bytes of samples (a 1000-vehicle fleet keeps
about its last 6 minutes), and its newest ``EVENTS_MAX`` events. The log is encoded when a client lists it (the
size in LOG_ENTRY) and that copy is what LOG_REQUEST_DATA serves until the next listing.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_encode import encode_array
from flycam_sitl.adapters.mavlink.telemetry import Snapshot

RATE_HZ = 5.0  # samples per vehicle-second
FLEET_BUDGET = 128 << 20  # bytes of samples the whole fleet may hold
EVENTS_MAX = 4096  # HEARTBEATs and STATUSTEXTs kept per vehicle (the newest)
# one sample of one vehicle: float32 x3 pos, vel, euler, omega; int32 lat, lon, alt_mm, rel_alt_mm; uint16 heading
SAMPLE_BYTES = 4 * 12 + 4 * 4 + 2


@dataclass(frozen=True)
class LogCopy:
    """A vehicle's log encoded at one moment: the bytes and the unix time of its first record."""

    data: bytes
    start_unix: float


def rows_for(minutes: float, vehicles: int) -> int:
    """Samples each vehicle keeps: ``minutes`` at RATE_HZ, at most FLEET_BUDGET for the fleet, at least one second."""
    if minutes <= 0:
        return 0
    want = int(math.ceil(minutes * 60.0 * RATE_HZ))
    budget = FLEET_BUDGET // max(1, vehicles * SAMPLE_BYTES)
    return max(int(RATE_HZ), min(want, budget))


class FleetFlightLog:
    """The samples of every vehicle in one ring (rows, vehicles, ...) written at one time per row, and each
    vehicle's events."""

    def __init__(self, vehicles: int, rows: int, unix_start: float, sysids: list[int]) -> None:
        self.n, self.rows = vehicles, rows
        self.unix_start = unix_start
        self.sysids = sysids
        self.t = np.full(rows, np.nan)
        self.f32 = np.zeros((rows, vehicles, 12), np.float32)  # pos, vel, euler, omega
        self.i32 = np.zeros((rows, vehicles, 4), np.int32)  # lat, lon, alt_mm, rel_alt_mm
        self.hdg = np.zeros((rows, vehicles), np.uint16)
        self.count = 0  # rows written since start (the ring's head is count % rows)
        self.next_t = 0.0
        self.erased = np.full(vehicles, -math.inf)  # per vehicle: samples before this sim time were erased
        self.events: list[collections.deque[tuple[float, bytes]]] = [
            collections.deque(maxlen=EVENTS_MAX) for _ in range(vehicles)
        ]
        self._mav = [mavlink.MAVLink(None, srcSystem=s, srcComponent=1) for s in sysids]

    # ------------------------------------------------------------------ recording
    def due(self, t: float) -> bool:
        return t >= self.next_t

    def record(self, t: float, snap: Snapshot) -> None:
        """One sample of every vehicle (the fleet calls this when :meth:`due`)."""
        a = snap.arrays
        r = self.count % self.rows
        self.t[r] = t
        f = self.f32[r]
        f[:, 0:3], f[:, 3:6], f[:, 6:9], f[:, 9:12] = a.pos, a.vel, a.euler, a.omega
        i = self.i32[r]
        i[:, 0], i[:, 1], i[:, 2], i[:, 3] = a.lat, a.lon, a.alt_mm, a.rel_alt_mm
        self.hdg[r] = np.clip(a.hdg_cdeg, 0, 35999)
        self.count += 1
        self.next_t = max(self.next_t + 1.0 / RATE_HZ, t)

    def event(self, vehicle: int, t: float, msg: mavlink.MAVLink_message) -> None:
        """A HEARTBEAT or STATUSTEXT of the vehicle, packed now."""
        self.events[vehicle].append((t, msg.pack(self._mav[vehicle])))

    def erase(self, vehicle: int, t: float) -> None:
        """LOG_ERASE: the vehicle's log starts again now."""
        self.erased[vehicle] = t
        self.events[vehicle].clear()

    # ------------------------------------------------------------------ reading
    def _rows(self, vehicle: int) -> np.ndarray:
        """Ring indices of the vehicle's samples, oldest first."""
        n = min(self.count, self.rows)
        idx = (np.arange(self.count - n, self.count) % self.rows) if n else np.zeros(0, np.int64)
        kept: np.ndarray = idx[self.t[idx] >= self.erased[vehicle]]
        return kept

    def copy(self, vehicle: int) -> LogCopy:
        """The vehicle's log as .tlog bytes, records in time order (a time's samples before its events); assembled
        with numpy (a 60-minute log is 54000 frames)."""
        idx = self._rows(vehicle)
        t = self.t[idx]
        m = len(t)
        f = self.f32[idx, vehicle].astype(np.float64)
        i = self.i32[idx, vehicle].astype(np.int64)
        ms = np.rint(t * 1000.0).astype(np.int64)
        sysid = self.sysids[vehicle]
        seq = (np.arange(m, dtype=np.int64) * 3) % 256
        vel_cms = np.clip(np.rint(f[:, 3:6] * 100.0), -32768, 32767).astype(np.int64)
        columns = [
            (mavlink.MAVLink_global_position_int_message, {
                "time_boot_ms": ms, "lat": i[:, 0], "lon": i[:, 1], "alt": i[:, 2], "relative_alt": i[:, 3],
                "vx": vel_cms[:, 0], "vy": vel_cms[:, 1], "vz": vel_cms[:, 2], "hdg": self.hdg[idx, vehicle],
            }),
            (mavlink.MAVLink_local_position_ned_message, {
                "time_boot_ms": ms, "x": f[:, 0], "y": f[:, 1], "z": f[:, 2], "vx": f[:, 3], "vy": f[:, 4],
                "vz": f[:, 5],
            }),
            (mavlink.MAVLink_attitude_message, {
                "time_boot_ms": ms, "roll": f[:, 6], "pitch": f[:, 7], "yaw": f[:, 8],
                "rollspeed": f[:, 9], "pitchspeed": f[:, 10], "yawspeed": f[:, 11],
            }),
        ]  # fmt: skip
        # pieces of bytes in one source buffer: (start, length, time, rank); rank orders the pieces of one time
        stamps = ((self.unix_start + t) * 1e6).astype(">u8").view(np.uint8)  # 8 bytes per sample
        buffers: list[np.ndarray] = [stamps]
        starts, lengths, times, ranks = [], [], [], []
        base = len(stamps)
        for k, (cls, values) in enumerate(columns):
            data, offsets = (
                encode_array(cls, values, (seq + k) % 256, sysid)
                if m
                else (np.zeros(0, np.uint8), np.zeros(1, np.int64))
            )
            starts += [np.arange(m, dtype=np.int64) * 8, base + offsets[:-1]]  # its stamp, then the frame
            lengths += [np.full(m, 8, np.int64), np.diff(offsets)]
            times += [t, t]
            ranks += [np.full(m, 2 * k), np.full(m, 2 * k + 1)]
            buffers.append(data)
            base += len(data)
        events = [(te, int((self.unix_start + te) * 1e6).to_bytes(8, "big") + frame)
                  for te, frame in self.events[vehicle] if te >= self.erased[vehicle]]  # fmt: skip
        if events:
            blob = np.frombuffer(b"".join(e[1] for e in events), np.uint8)
            lens = np.array([len(e[1]) for e in events], np.int64)
            starts.append(base + np.concatenate(([0], np.cumsum(lens)[:-1])))
            lengths.append(lens)
            times.append(np.array([e[0] for e in events]))
            ranks.append(6 + np.arange(len(events)))  # after the samples of their time, in the order they came
            buffers.append(blob)
        src = np.concatenate(buffers)
        start, length = np.concatenate(starts), np.concatenate(lengths)
        when, rank = np.concatenate(times), np.concatenate(ranks)
        order = np.lexsort((rank, when))
        start, length = start[order], length[order]
        dest = np.concatenate(([0], np.cumsum(length)[:-1]))
        gather = np.repeat(start - dest, length) + np.arange(int(length.sum()))
        first = float(when.min()) if len(when) else 0.0
        return LogCopy(src[gather].tobytes(), self.unix_start + first)
