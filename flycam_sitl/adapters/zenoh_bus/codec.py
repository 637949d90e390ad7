"""Versioned compact binary payloads for the Zenoh bus (schema: docs/zenoh.md).

Every payload starts with the same 16-byte little-endian header::

    offset size type   field
    0      2    bytes  magic  b"FZ"
    2      1    u8     version (VERSION = 1)
    3      1    u8     kind    (1 = AgentState, 2 = TargetState, 3 = TrafficState)
    4      4    u32    seq     publisher's sample counter (wraps)
    8      8    f64    t       simulation (or vehicle) time, s

followed by the kind's body. Decoding raises :class:`PayloadError` (a ValueError) on a wrong magic, version, kind
or length and on any NaN/inf or otherwise impossible value, so a receiver can log and drop the sample.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

MAGIC = b"FZ"
VERSION = 1
KIND_AGENT = 1
KIND_TARGET = 2
KIND_TRAFFIC = 3

_HEADER = struct.Struct("<2sBBId")
# agent: id u16, flags u16, x[3] f64, v[3] f64, q[4] f32 (w, x, y, z; body-to-NED)
_AGENT = struct.Struct("<2sBBId HH 3d 3d 4f")
# target: flags u32, t0 f64 (time the trajectory started), x[3], v[3], a[3] f64 (NED), q[4] f64,
# omega[3], alpha[3] f64 (world frame angular velocity and acceleration, rad/s, rad/s^2), size[3] f64 (m, b1 b2 b3)
_TARGET = struct.Struct("<2sBBId Id 3d 3d 3d 4d 3d 3d 3d")
# traffic: id u16 (the camera whose agent is gone), flags u16, sysid u8, autopilot u8 (MAV_AUTOPILOT), x[3] f64,
# v[3] f64, q[4] f32: a vehicle's own estimate as it reports it to a ground station
_TRAFFIC = struct.Struct("<2sBBId HH BB 3d 3d 4f")

AGENT_SIZE = _AGENT.size
TARGET_SIZE = _TARGET.size
TRAFFIC_SIZE = _TRAFFIC.size
HEADER_SIZE = _HEADER.size

FLAG_AIRBORNE = 1
FLAG_OFFBOARD = 2
FLAG_READY = 4  # agent: airborne in offboard, waiting for (or flying) the mission
PHASE_SHIFT = 8  # agent: bits 8-11 of flags carry its AgentPhase (0 = not told; the layout is unchanged)
PHASE_MASK = 0xF << PHASE_SHIFT
TRAFFIC_AIRBORNE = 1  # traffic: the vehicle reports itself in the air (or more than AIRBORNE above home)
TRAFFIC_ARMED = 2  # traffic: its HEARTBEAT says armed
TARGET_STARTED = 1  # target: moving along its trajectory since t0 (else at rest at its start pose)
MAX_ABS = 1.0e6  # metres, m/s, ...: anything larger is not a plausible state
#: s: times are the team clock's (UTC from the vehicles' SYSTEM_TIME, ~1.8e9 s) or a boot clock's: up to 2096
MAX_TIME_S = 4.0e9

F64 = npt.NDArray[np.float64]


class AgentPhase(enum.IntEnum):
    """An agent's phase (docs/agent.md), as carried in bits 8-11 of AgentState.flags."""

    UNKNOWN = 0  # an agent that does not tell
    CONNECT = 1
    TAKEOFF = 2
    OFFBOARD = 3
    READY = 4
    FORMATION = 5


def with_phase(flags: int, phase: AgentPhase) -> int:
    return (flags & ~PHASE_MASK) | (int(phase) << PHASE_SHIFT)


def phase_of(flags: int) -> AgentPhase:
    value = (flags & PHASE_MASK) >> PHASE_SHIFT
    return AgentPhase(value) if value in AgentPhase._value2member_map_ else AgentPhase.UNKNOWN


class PayloadError(ValueError):
    """A payload that is not a valid message of this schema."""


def _vec(values: object, n: int) -> F64:
    a = np.array(values, dtype=np.float64).reshape(n)
    return a


@dataclass(frozen=True)
class AgentState:
    """State one formation agent publishes about its own vehicle (NED, SI units)."""

    agent_id: int
    t: float
    x: F64
    v: F64
    q: F64 = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    flags: int = 0
    seq: int = 0

    @property
    def phase(self) -> AgentPhase:
        return phase_of(self.flags)


@dataclass(frozen=True)
class TargetState:
    """Pose, motion and size of the tracked target (NED, SI units; q is body-to-NED, scalar first)."""

    t: float
    x: F64
    v: F64
    a: F64
    q: F64
    omega: F64
    size: F64
    alpha: F64 = field(default_factory=lambda: np.zeros(3))
    t0: float = 0.0
    flags: int = 0
    seq: int = 0

    @property
    def started(self) -> bool:
        return bool(self.flags & TARGET_STARTED)


@dataclass(frozen=True)
class TrafficState:
    """A vehicle flying without its agent on the bus, as a ground station sees it (its own estimate, mission frame
    NED, SI units). ``agent_id`` is the camera whose agent is gone (the vehicle it flew), so a reader keeps the same
    identity (and motion estimate) for the vehicle before and after its agent died."""

    agent_id: int
    t: float  # the vehicle's own time of the position (its telemetry stamps, continued across reboots)
    x: F64
    v: F64
    q: F64 = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    flags: int = 0
    sysid: int = 0
    autopilot: int = 0  # MAV_AUTOPILOT of its HEARTBEAT (12 PX4, 3 ArduPilot)
    seq: int = 0

    @property
    def airborne(self) -> bool:
        return bool(self.flags & TRAFFIC_AIRBORNE)


def _check_finite(values: tuple[float, ...] | list[float], what: str) -> None:
    for value in values:
        if not math.isfinite(value) or abs(value) > MAX_ABS:
            raise PayloadError(f"{what}: non-finite or out-of-range value {value!r}")


def _check_times(values: list[float], what: str) -> None:
    for value in values:
        if not math.isfinite(value) or abs(value) > MAX_TIME_S:
            raise PayloadError(f"{what}: non-finite or out-of-range time {value!r}")


def _check_state(t: float, vals: list[float], what: str) -> tuple[float, ...]:
    """The checks every decoded vehicle state (an agent's, a traffic sample) passes: its time (the team clock's
    range, not negative), x, v and the quaternion (vals[6:10]); the quaternion."""
    _check_times([t], what)
    _check_finite(vals, what)
    if t < 0.0:
        raise PayloadError(f"{what}: negative time {t}")
    q = tuple(vals[6:10])
    _check_quat(q, what)
    return q


def _check_quat(q: tuple[float, ...], what: str) -> None:
    n = math.sqrt(sum(c * c for c in q))
    if not 0.9 < n < 1.1:
        raise PayloadError(f"{what}: quaternion norm {n:.3g} is not 1")


def encode_agent(s: AgentState) -> bytes:
    if not 0 <= s.agent_id <= 0xFFFF:
        raise ValueError(f"agent_id {s.agent_id} out of range 0..65535")
    vals = [float(s.t), *map(float, _vec(s.x, 3)), *map(float, _vec(s.v, 3)), *map(float, _vec(s.q, 4))]
    _check_times(vals[:1], "AgentState")
    _check_finite(vals[1:], "AgentState")
    return _AGENT.pack(
        MAGIC, VERSION, KIND_AGENT, s.seq & 0xFFFFFFFF, vals[0], s.agent_id, s.flags & 0xFFFF, *vals[1:]
    )


def encode_target(s: TargetState) -> bytes:
    parts = [_vec(s.x, 3), _vec(s.v, 3), _vec(s.a, 3), _vec(s.q, 4), _vec(s.omega, 3), _vec(s.alpha, 3),
             _vec(s.size, 3)]
    vals = [float(s.t0), *(float(v) for p in parts for v in p)]
    _check_times([float(s.t), vals[0]], "TargetState")
    _check_finite(vals[1:], "TargetState")
    return _TARGET.pack(MAGIC, VERSION, KIND_TARGET, s.seq & 0xFFFFFFFF, float(s.t), s.flags & 0xFFFFFFFF, *vals)


def encode_traffic(s: TrafficState) -> bytes:
    if not 0 <= s.agent_id <= 0xFFFF:
        raise ValueError(f"agent_id {s.agent_id} out of range 0..65535")
    if not 0 <= s.sysid <= 0xFF or not 0 <= s.autopilot <= 0xFF:
        raise ValueError(f"sysid {s.sysid} / autopilot {s.autopilot} out of range 0..255")
    vals = [float(s.t), *map(float, _vec(s.x, 3)), *map(float, _vec(s.v, 3)), *map(float, _vec(s.q, 4))]
    _check_times(vals[:1], "TrafficState")  # the team clock's UTC, as an agent's stamp
    _check_finite(vals[1:], "TrafficState")
    return _TRAFFIC.pack(MAGIC, VERSION, KIND_TRAFFIC, s.seq & 0xFFFFFFFF, vals[0], s.agent_id, s.flags & 0xFFFF,
                         s.sysid, s.autopilot, *vals[1:])  # fmt: skip


def _header(buf: bytes, kind: int, size: int) -> None:
    if len(buf) < HEADER_SIZE:
        raise PayloadError(f"payload of {len(buf)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, version, got_kind, _seq, _t = _HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise PayloadError(f"bad magic {magic!r} (expected {MAGIC!r})")
    if version != VERSION:
        raise PayloadError(f"unsupported payload version {version} (this build speaks {VERSION})")
    if got_kind != kind:
        raise PayloadError(f"payload kind {got_kind}, expected {kind}")
    if len(buf) != size:
        raise PayloadError(f"payload of kind {kind} must be {size} bytes, got {len(buf)}")


def decode_agent(buf: bytes) -> AgentState:
    buf = bytes(buf)
    _header(buf, KIND_AGENT, AGENT_SIZE)
    _m, _v, _k, seq, t, agent_id, flags, *vals = _AGENT.unpack(buf)
    q = _check_state(t, vals, "AgentState")
    return AgentState(
        agent_id=agent_id, t=t, x=np.array(vals[0:3]), v=np.array(vals[3:6]), q=np.array(q), flags=flags, seq=seq
    )


def decode_target(buf: bytes) -> TargetState:
    buf = bytes(buf)
    _header(buf, KIND_TARGET, TARGET_SIZE)
    _m, _v, _k, seq, t, flags, t0, *vals = _TARGET.unpack(buf)
    _check_times([t, t0], "TargetState")
    _check_finite(vals, "TargetState")
    if t < 0.0 or t0 < 0.0 or t0 > t + 1e-9:
        raise PayloadError(f"TargetState: times must satisfy 0 <= t0 <= t, got t0={t0} t={t}")
    q = tuple(vals[9:13])
    _check_quat(q, "TargetState")
    size = np.array(vals[19:22])
    if np.any(size <= 0.0):
        raise PayloadError(f"TargetState: size must be positive, got {size.tolist()}")
    return TargetState(
        t=t,
        x=np.array(vals[0:3]),
        v=np.array(vals[3:6]),
        a=np.array(vals[6:9]),
        q=np.array(q) / np.linalg.norm(q),
        omega=np.array(vals[13:16]),
        alpha=np.array(vals[16:19]),
        size=size,
        t0=t0,
        flags=flags,
        seq=seq,
    )


def decode_traffic(buf: bytes) -> TrafficState:
    buf = bytes(buf)
    _header(buf, KIND_TRAFFIC, TRAFFIC_SIZE)
    _m, _v, _k, seq, t, agent_id, flags, sysid, autopilot, *vals = _TRAFFIC.unpack(buf)
    q = _check_state(t, vals, "TrafficState")
    return TrafficState(agent_id=agent_id, t=t, x=np.array(vals[0:3]), v=np.array(vals[3:6]), q=np.array(q),
                        flags=flags, sysid=sysid, autopilot=autopilot, seq=seq)  # fmt: skip
