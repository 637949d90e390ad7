"""The periodic streams as columns for the batched encoder (batch_encode.py): the twins of telemetry.py's builders.

:class:`SnapshotArrays` is the frame's fleet telemetry as numpy arrays (``make_snapshot`` fills it beside the Python
lists). For every stream that is a pure function of the snapshot and the vehicle's boot time, :data:`BATCHED` gives
its pymavlink class and a function building the columns of all due rows at once. Each column holds exactly the value
the builder passes to pymavlink (same float64 arithmetic, same integer rounding), so the batched frames are
byte-identical to pymavlink's; tests/mavlink/test_telemetry_encoder.py checks it through two whole fleets.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
T = TypeVar("T")


@dataclass(frozen=True)
class SnapshotArrays:
    """Per vehicle: (B, 3) pos, vel, euler, omega, accel (body FRD specific force), (B, 4) quat; int64 lat, lon
    (1e-7 deg), alt_mm, rel_alt_mm, hdg_cdeg, cog_cdeg, (B, 3) vel_cms; groundspeed (m/s)."""

    pos: F64
    vel: F64
    euler: F64
    quat: F64
    omega: F64
    accel: F64
    lat: I64
    lon: I64
    alt_mm: I64
    rel_alt_mm: I64
    vel_cms: I64
    hdg_cdeg: I64
    groundspeed: F64
    cog_cdeg: I64


class _AsList(Generic[T]):
    """One field of ``obj.arrays`` as a Python list, made on first access and then kept in the instance (a non-data
    descriptor: the instance's own attribute wins from then on)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: ListViews, owner: type | None = None) -> T:
        value: T = getattr(obj.arrays, self.name).tolist()
        obj.__dict__[self.name] = value
        return value


class ListViews:
    """The arrays as Python lists indexed by vehicle (what the pymavlink builders read), each made on its first use
    in a frame: with the batched encoder most of them are never needed."""

    arrays: SnapshotArrays
    pos: _AsList[list[list[float]]] = _AsList()
    vel: _AsList[list[list[float]]] = _AsList()
    euler: _AsList[list[list[float]]] = _AsList()
    quat: _AsList[list[list[float]]] = _AsList()
    omega: _AsList[list[list[float]]] = _AsList()
    accel: _AsList[list[list[float]]] = _AsList()
    lat: _AsList[list[int]] = _AsList()
    lon: _AsList[list[int]] = _AsList()
    alt_mm: _AsList[list[int]] = _AsList()
    rel_alt_mm: _AsList[list[int]] = _AsList()
    vel_cms: _AsList[list[list[int]]] = _AsList()
    hdg_cdeg: _AsList[list[int]] = _AsList()
    groundspeed: _AsList[list[float]] = _AsList()
    cog_cdeg: _AsList[list[int]] = _AsList()

@dataclass(frozen=True)
class Rows:
    """The due rows of one stream: vehicle index, time since the vehicle's boot (ms, us), GPS quality; and what the
    streams of :data:`VEHICLE_FIELDS` read besides the snapshot arrays (given for those streams only)."""

    b: NDArray[np.intp]
    ms: I64
    us: I64
    gps: Sequence[tuple[int, int, int, int]] | None  # per vehicle (the snapshot's), None: ideal
    unix_usec: int = 0  # the snapshot's time_unix_usec (SYSTEM_TIME)
    home: tuple[I64, I64, I64] | None = None  # per row home latitude, longitude (1e-7 deg), altitude mm (HOME_POSITION)
    landed: I64 | None = None  # per row the vehicle's landed_state (EXTENDED_SYS_STATE)
    status: I64 | None = None  # per row (health, mV, cA, %) of telemetry.sys_status_row; load, present (SYS_STATUS)
    load: int = 0
    present: int = 0


def rows(b: NDArray[np.intp], time_boot_ms: int, time_usec: int, boot_time: F64,
         gps: Sequence[tuple[int, int, int, int]] | None, clock_rate: F64 | None = None,
         **extra: Any) -> Rows:  # fmt: skip
    """``boot_time`` (sim s, per row) as the builders' ``_ms``/``_us``: max(0, t - int(boot_time * 1e3)), and with a
    ``clock_rate`` (boot s per sim s, per row) other than 1 the drifting boot clock's microseconds (and their whole
    milliseconds); ``extra``: the optional fields of :class:`Rows`."""
    ms = np.maximum(0, time_boot_ms - (boot_time * 1e3).astype(np.int64))
    us = np.maximum(0, time_usec - (boot_time * 1e6).astype(np.int64))
    if clock_rate is not None:
        drift = clock_rate != 1.0
        if drift.any():
            us_d = np.maximum(0, ((time_usec - (boot_time * 1e6).astype(np.int64)) * clock_rate).astype(np.int64))
            us = np.where(drift, us_d, us)
            ms = np.where(drift, us_d // 1000, ms)
    return Rows(b, ms, us, gps, **extra)


Columns = dict[str, Any]


def _attitude(a: SnapshotArrays, r: Rows) -> Columns:
    e, w = a.euler[r.b], a.omega[r.b]
    return {"time_boot_ms": r.ms, "roll": e[:, 0], "pitch": e[:, 1], "yaw": e[:, 2],
            "rollspeed": w[:, 0], "pitchspeed": w[:, 1], "yawspeed": w[:, 2]}  # fmt: skip


def _attitude_quaternion(a: SnapshotArrays, r: Rows) -> Columns:
    q, w = a.quat[r.b], a.omega[r.b]
    return {"time_boot_ms": r.ms, "q1": q[:, 0], "q2": q[:, 1], "q3": q[:, 2], "q4": q[:, 3],
            "rollspeed": w[:, 0], "pitchspeed": w[:, 1], "yawspeed": w[:, 2], "repr_offset_q": 0.0}  # fmt: skip


def _local_position_ned(a: SnapshotArrays, r: Rows) -> Columns:
    x, v = a.pos[r.b], a.vel[r.b]
    return {"time_boot_ms": r.ms, "x": x[:, 0], "y": x[:, 1], "z": x[:, 2],
            "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2]}  # fmt: skip


def _global_position_int(a: SnapshotArrays, r: Rows) -> Columns:
    u = a.vel_cms[r.b]
    return {"time_boot_ms": r.ms, "lat": a.lat[r.b], "lon": a.lon[r.b], "alt": a.alt_mm[r.b],
            "relative_alt": a.rel_alt_mm[r.b], "vx": u[:, 0], "vy": u[:, 1], "vz": u[:, 2],
            "hdg": a.hdg_cdeg[r.b]}  # fmt: skip


def _vfr_hud(a: SnapshotArrays, r: Rows) -> Columns:
    gs = a.groundspeed[r.b]
    return {"airspeed": gs, "groundspeed": gs, "heading": a.hdg_cdeg[r.b] // 100, "throttle": 0,
            "alt": a.alt_mm[r.b] * 1e-3, "climb": -a.vel[r.b, 2]}  # fmt: skip


def _pressure(alt: NDArray[Any]) -> F64:
    # Python's pow, as the builder: numpy's float64 power differs from it in the last bit for ~5 % of inputs
    p: list[float] = [1013.25 * (1.0 - 2.25577e-5 * h) ** 5.25588 if h < 40000 else 0.0 for h in alt.tolist()]
    return np.array(p, np.float64)


def _highres_imu(a: SnapshotArrays, r: Rows) -> Columns:
    f, w = a.accel[r.b], a.omega[r.b]
    alt = a.alt_mm[r.b] * 1e-3
    return {"time_usec": r.us, "xacc": f[:, 0], "yacc": f[:, 1], "zacc": f[:, 2],
            "xgyro": w[:, 0], "ygyro": w[:, 1], "zgyro": w[:, 2], "xmag": 0.21, "ymag": 0.0, "zmag": 0.42,
            "abs_pressure": _pressure(alt), "diff_pressure": 0.0, "pressure_alt": alt,
            "temperature": 25.0, "fields_updated": 0x1FFF, "id": 0}  # fmt: skip


def _altitude(a: SnapshotArrays, r: Rows) -> Columns:
    amsl = a.alt_mm[r.b] * 1e-3
    rel = a.rel_alt_mm[r.b] * 1e-3
    return {"time_usec": r.us, "altitude_monotonic": amsl, "altitude_amsl": amsl, "altitude_local": -a.pos[r.b, 2],
            "altitude_relative": rel, "altitude_terrain": rel, "bottom_clearance": rel}  # fmt: skip


def _gps_raw_int(a: SnapshotArrays, r: Rows) -> Columns:
    n = len(r.b)
    if r.gps is None:
        q = np.broadcast_to(np.array([mavlink.GPS_FIX_TYPE_3D_FIX, 80, 120, 12], np.int64), (n, 4))
        h_acc, v_acc = np.full(n, 500, np.int64), np.full(n, 800, np.int64)
    else:
        q = np.array(r.gps, np.int64).reshape(-1, 4)[r.b]
        h_acc, v_acc = q[:, 1] * 6, q[:, 2] * 6
    alt = a.alt_mm[r.b]
    vel = np.minimum(a.groundspeed[r.b] * 100, 65534).astype(np.int64)  # min(int(gs * 100), 65534): gs >= 0
    return {"time_usec": r.us, "fix_type": q[:, 0], "lat": a.lat[r.b], "lon": a.lon[r.b], "alt": alt,
            "eph": q[:, 1], "epv": q[:, 2], "vel": vel, "cog": a.cog_cdeg[r.b], "satellites_visible": q[:, 3],
            "alt_ellipsoid": alt, "h_acc": h_acc, "v_acc": v_acc, "vel_acc": 200, "hdg_acc": 0, "yaw": 0}  # fmt: skip


def _system_time(a: SnapshotArrays, r: Rows) -> Columns:
    return {"time_unix_usec": r.unix_usec, "time_boot_ms": r.ms}


def _home_position(a: SnapshotArrays, r: Rows) -> Columns:
    assert r.home is not None
    lat, lon, alt = r.home
    q = np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), (len(r.b), 4))
    return {"latitude": lat, "longitude": lon, "altitude": alt, "x": 0.0, "y": 0.0, "z": 0.0, "q": q,
            "approach_x": 0.0, "approach_y": 0.0, "approach_z": 0.0, "time_usec": r.us}  # fmt: skip


def _sys_status(a: SnapshotArrays, r: Rows) -> Columns:
    assert r.status is not None
    st = r.status
    return {"onboard_control_sensors_present": r.present, "onboard_control_sensors_enabled": r.present,
            "onboard_control_sensors_health": st[:, 0], "load": r.load, "voltage_battery": st[:, 1],
            "current_battery": st[:, 2], "battery_remaining": st[:, 3], "drop_rate_comm": 0, "errors_comm": 0,
            "errors_count1": 0, "errors_count2": 0, "errors_count3": 0, "errors_count4": 0,
            "onboard_control_sensors_present_extended": 0, "onboard_control_sensors_enabled_extended": 0,
            "onboard_control_sensors_health_extended": 0}  # fmt: skip


def _extended_sys_state(a: SnapshotArrays, r: Rows) -> Columns:
    return {"vtol_state": mavlink.MAV_VTOL_STATE_UNDEFINED, "landed_state": r.landed}


# the optional Rows field each of these streams needs (filled by the caller from the snapshot or the vehicles)
VEHICLE_FIELDS = {"SYSTEM_TIME": "unix_usec", "HOME_POSITION": "home", "EXTENDED_SYS_STATE": "landed",
                  "SYS_STATUS": "status"}

# stream name (telemetry.STREAMS) -> its pymavlink class and the columns of its due rows
BATCHED: dict[str, tuple[type, Callable[[SnapshotArrays, Rows], Columns]]] = {
    "ATTITUDE": (mavlink.MAVLink_attitude_message, _attitude),
    "ATTITUDE_QUATERNION": (mavlink.MAVLink_attitude_quaternion_message, _attitude_quaternion),
    "LOCAL_POSITION_NED": (mavlink.MAVLink_local_position_ned_message, _local_position_ned),
    "GLOBAL_POSITION_INT": (mavlink.MAVLink_global_position_int_message, _global_position_int),
    "VFR_HUD": (mavlink.MAVLink_vfr_hud_message, _vfr_hud),
    "HIGHRES_IMU": (mavlink.MAVLink_highres_imu_message, _highres_imu),
    "ALTITUDE": (mavlink.MAVLink_altitude_message, _altitude),
    "GPS_RAW_INT": (mavlink.MAVLink_gps_raw_int_message, _gps_raw_int),
    "SYSTEM_TIME": (mavlink.MAVLink_system_time_message, _system_time),
    "HOME_POSITION": (mavlink.MAVLink_home_position_message, _home_position),
    "EXTENDED_SYS_STATE": (mavlink.MAVLink_extended_sys_state_message, _extended_sys_state),
    "SYS_STATUS": (mavlink.MAVLink_sys_status_message, _sys_status),
}
