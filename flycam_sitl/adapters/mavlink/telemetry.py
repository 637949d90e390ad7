"""Telemetry streams: fleet-wide snapshot (numpy, once per frame), per-message builders, and the rate table.

The rate table is vectorized over (vehicle, link, stream): finding what is due in a frame is one numpy comparison for
the whole fleet, so per-vehicle Python only runs for messages actually sent. SET_MESSAGE_INTERVAL semantics: interval
> 0 us sets the period (clamped to the fleet frame period), 0 restores the default, -1 stops the stream.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import telemetry_battery as battery
from flycam_sitl.adapters.mavlink import telemetry_extra as extra
from flycam_sitl.adapters.mavlink.geo import offset_to_latlon
from flycam_sitl.adapters.mavlink.stream_phases import first_due, next_on_grid
from flycam_sitl.adapters.mavlink.telemetry_arrays import BATCHED, ListViews, SnapshotArrays
from flycam_sitl.adapters.mavlink.telemetry_home import clip_int as _clip_int
from flycam_sitl.adapters.mavlink.telemetry_home import home_fields
from flycam_sitl.core.so3 import R_to_euler, R_to_quat

# sensors reported present, enabled and healthy in SYS_STATUS (MAVSDK's health: gyro, accel, mag, GPS, prearm)
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
    | mavlink.MAV_SYS_STATUS_GEOFENCE  # healthy = no breach (MAVProxy's fence module reads it)
)

LINK_API = 0
LINK_GCS = 1


class VehicleView(Protocol):
    """What the builders read from a vehicle besides the physics snapshot."""

    sysid: int
    landed_state: int
    boot_time: float  # sim s of the vehicle's last boot: time_boot_ms / time_usec count from it
    clock_rate: float  # boot-clock s per sim s (1: no drift)

    @property
    def gps_ok(self) -> bool:
        """SYS_STATUS reports the GPS healthy (False while an injected GPS failure has it off)."""

    @property
    def prearm_ok(self) -> bool:
        """SYS_STATUS reports the PREARM_CHECK health bit (MAVSDK's is_armable)."""

    def battery_reading(self) -> battery.BatteryReading:
        """The battery monitor's reading (SYS_STATUS, BATTERY_STATUS; telemetry_battery.py)."""

    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        """HEARTBEAT of the vehicle's autopilot personality (mode numbering, base_mode, system_status)."""

    def mission_current(self) -> mavlink.MAVLink_mission_current_message:
        """MISSION_CURRENT of the vehicle's mission (current item, count, state, in mission mode)."""


@dataclass
class Snapshot(ListViews):
    """Fleet telemetry of one frame: numpy arrays (the batched encoder's columns) and, made on first use, the same
    values as Python lists indexed by vehicle (cheap to read per message: ``pos``, ``vel``, ``euler``, ``quat``,
    ``omega``, ``accel``, ``lat``, ``lon``, ``alt_mm``, ``rel_alt_mm``, ``vel_cms``, ``hdg_cdeg``, ``groundspeed``,
    ``cog_cdeg``; telemetry_arrays.ListViews)."""

    time_boot_ms: int
    time_usec: int
    time_unix_usec: int
    home_lat_e7: list[int]  # per vehicle: its home (= spawn point, origin of its LOCAL_NED frame)
    home_lon_e7: list[int]
    home_alt_mm: list[int]  # per vehicle: its home altitude (the fleet's plus the vehicle's origin error)
    load: int  # fleet loop load, 0..1000
    arrays: SnapshotArrays
    gps: list[tuple[int, int, int, int]] | None = None  # per vehicle (fix type, eph, epv, satellites); None: ideal


def make_snapshot(
    t_sim: float,
    unix_start: float,
    home: tuple[float, float, float],
    x: np.ndarray,
    v: np.ndarray,
    R: np.ndarray,
    omega: np.ndarray,
    accel_world: np.ndarray,
    spawn: np.ndarray,
    load: float = 0.0,
    *,
    gravity: float | np.ndarray,
    gps: list[tuple[int, int, int, int]] | None = None,
    alt_bias: np.ndarray | float = 0.0,
) -> Snapshot:
    """Telemetry for the whole fleet from the core state arrays (NED, FRD).

    ``x`` is each vehicle's position in its own local frame (origin at its spawn point, as every PX4 instance has its
    own EKF origin); ``spawn`` (B,3) places those origins in the fleet frame whose origin is ``home``. ``gravity``
    (scalar or (B,)) is the g of the simulated physics (the airframe's), so HIGHRES_IMU reports the specific force the
    model produces: at rest exactly -g along body z. ``x``, ``v``, ``R`` are what the vehicle reports (the truth, or
    the estimate of apps/sitl/estimate.py), ``gps`` its GPS fix quality, ``alt_bias`` (B,) each origin's altitude error.
    """
    lat0, lon0, alt0 = home
    # the fleet's finite guard keeps the state finite; clipping keeps the integer fields in range
    x = np.clip(x, -1e9, 1e9)
    lat, lon = offset_to_latlon(lat0, lon0, spawn[:, 0] + x[:, 0], spawn[:, 1] + x[:, 1])
    euler = np.stack(R_to_euler(R), axis=1)
    quat = R_to_quat(R)
    f_world = accel_world.copy()
    f_world[:, 2] -= gravity
    accel_body = np.einsum("bji,bj->bi", R, f_world)
    hdg = np.degrees(euler[:, 2]) % 360.0
    gs = np.hypot(v[:, 0], v[:, 1])
    cog = np.degrees(np.arctan2(v[:, 1], v[:, 0])) % 360.0
    home_lat_e7, home_lon_e7, home_alt_mm = home_fields(home, spawn, alt_bias, len(x))
    arrays = SnapshotArrays(
        pos=x, vel=v.copy(), euler=euler, quat=quat, omega=omega.copy(), accel=accel_body,  # copies: the fleet's
        # state arrays advance in place, a snapshot keeps its frame's values
        lat=_clip_int(lat * 1e7, -900_000_000, 900_000_000),
        lon=_clip_int(lon * 1e7, -1_800_000_000, 1_800_000_000),
        alt_mm=_clip_int((alt0 + alt_bias - x[:, 2]) * 1000.0, -(2**31) + 1, 2**31 - 1),
        rel_alt_mm=_clip_int(-x[:, 2] * 1000.0, -(2**31) + 1, 2**31 - 1),
        vel_cms=np.clip(np.rint(v * 100.0), -32767, 32767).astype(np.int64),
        hdg_cdeg=_clip_int(hdg * 100.0, 0, 35999), groundspeed=gs, cog_cdeg=_clip_int(cog * 100.0, 0, 35999),
    )  # fmt: skip
    return Snapshot(
        time_boot_ms=int(round(t_sim * 1000.0)) & 0xFFFFFFFF,  # rounded: sim times like 0.29 are 289.99.. ms
        time_usec=int(round(t_sim * 1e6)),
        time_unix_usec=int((unix_start + t_sim) * 1e6),  # the team clock: team_time.utc_of
        home_lat_e7=home_lat_e7,
        home_lon_e7=home_lon_e7,
        home_alt_mm=home_alt_mm,
        load=int(min(max(load, 0.0), 1.0) * 1000),
        arrays=arrays,
        gps=gps,
    )  # fmt: skip


# ------------------------------------------------------------------ builders
Builder = Callable[[Snapshot, int, VehicleView], mavlink.MAVLink_message]


def _ms(s: Snapshot, v: VehicleView) -> int:  # a drifting boot clock: its microseconds' whole ms
    return _us(s, v) // 1000 if v.clock_rate != 1.0 else max(0, s.time_boot_ms - int(v.boot_time * 1e3))


def _us(s: Snapshot, v: VehicleView) -> int:  # clock_rate: a drifting boot clock (1.0: the integers exactly)
    return max(0, int((s.time_usec - int(v.boot_time * 1e6)) * v.clock_rate))


def _heartbeat(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return v.heartbeat()


PRESENT = SENSORS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY  # SYS_STATUS sensors present and enabled


def sys_status_row(v: VehicleView) -> tuple[int, int, int, int]:
    """SYS_STATUS's per-vehicle fields: sensors health, voltage_battery mV, current_battery cA, battery_remaining %
    (the builder's, and the batched encoder's column twin's: telemetry_arrays._sys_status)."""
    r = v.battery_reading()
    return (sys_status_health(v, battery.healthy(r)), *battery.sys_status_fields(r))


def sys_status_health(v: VehicleView, battery_healthy: bool) -> int:
    """SYS_STATUS's sensors health of vehicle ``v`` whose battery health bit is ``battery_healthy``."""
    health: int = SENSORS if v.prearm_ok else SENSORS & ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
    if not v.gps_ok:
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
    if battery_healthy:
        health |= mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    return health


def _sys_status(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    health, mv, ca, pct = sys_status_row(v)
    return mavlink.MAVLink_sys_status_message(PRESENT, PRESENT, health, s.load, mv, ca, pct, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def _system_time(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_system_time_message(s.time_unix_usec, _ms(s, v))


def _gps_raw_int(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    alt = s.alt_mm[b]
    fix, eph, epv, sats = (mavlink.GPS_FIX_TYPE_3D_FIX, 80, 120, 12) if s.gps is None else s.gps[b]
    h_acc, v_acc = (500, 800) if s.gps is None else (eph * 6, epv * 6)  # mm
    return mavlink.MAVLink_gps_raw_int_message(
        _us(s, v), fix, s.lat[b], s.lon[b], alt, eph, epv,
        min(int(s.groundspeed[b] * 100), 65534), s.cog_cdeg[b], sats, alt, h_acc, v_acc, 200, 0, 0,
    )  # fmt: skip


def _attitude(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_attitude_message(_ms(s, v), *s.euler[b], *s.omega[b])


def _attitude_quaternion(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    q = s.quat[b]
    w = s.omega[b]
    return mavlink.MAVLink_attitude_quaternion_message(
        _ms(s, v), q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0.0, 0.0, 0.0, 0.0]
    )


def _local_position_ned(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_local_position_ned_message(_ms(s, v), *s.pos[b], *s.vel[b])


def _global_position_int(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    u = s.vel_cms[b]
    return mavlink.MAVLink_global_position_int_message(
        _ms(s, v), s.lat[b], s.lon[b], s.alt_mm[b], s.rel_alt_mm[b], u[0], u[1], u[2], s.hdg_cdeg[b]
    )


def _vfr_hud(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    gs = s.groundspeed[b]
    return mavlink.MAVLink_vfr_hud_message(gs, gs, s.hdg_cdeg[b] // 100, 0, s.alt_mm[b] * 1e-3, -s.vel[b][2])


def _highres_imu(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    a = s.accel[b]
    w = s.omega[b]
    alt = s.alt_mm[b] * 1e-3
    pressure = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588 if alt < 40000 else 0.0
    return mavlink.MAVLink_highres_imu_message(
        _us(s, v), a[0], a[1], a[2], w[0], w[1], w[2], 0.21, 0.0, 0.42, pressure, 0.0, alt, 25.0, 0x1FFF, 0
    )


def _altitude(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    amsl = s.alt_mm[b] * 1e-3
    rel = s.rel_alt_mm[b] * 1e-3
    return mavlink.MAVLink_altitude_message(_us(s, v), amsl, amsl, -s.pos[b][2], rel, rel, rel)


def _home_position(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_home_position_message(
        s.home_lat_e7[b], s.home_lon_e7[b], s.home_alt_mm[b], 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        _us(s, v),
    )  # fmt: skip


def _extended_sys_state(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, v.landed_state)


# stream order = column order of the rate table
STREAMS: list[tuple[int, str, Builder]] = [
    (mavlink.MAVLINK_MSG_ID_HEARTBEAT, "HEARTBEAT", _heartbeat),
    (mavlink.MAVLINK_MSG_ID_SYS_STATUS, "SYS_STATUS", _sys_status),
    (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME", _system_time),
    (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, "GPS_RAW_INT", _gps_raw_int),
    (mavlink.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE", _attitude),
    (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, "ATTITUDE_QUATERNION", _attitude_quaternion),
    (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "LOCAL_POSITION_NED", _local_position_ned),
    (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "GLOBAL_POSITION_INT", _global_position_int),
    (mavlink.MAVLINK_MSG_ID_VFR_HUD, "VFR_HUD", _vfr_hud),
    (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, "HIGHRES_IMU", _highres_imu),
    (mavlink.MAVLINK_MSG_ID_ALTITUDE, "ALTITUDE", _altitude),
    (mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, "BATTERY_STATUS", battery.battery_status),
    (mavlink.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION", _home_position),
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE", _extended_sys_state),
    # what ArduPilot's stream groups carry besides the above (telemetry_extra.py); PX4 leaves them off by default
    (mavlink.MAVLINK_MSG_ID_TIMESYNC, "TIMESYNC", extra.timesync_request),
    (mavlink.MAVLINK_MSG_ID_RAW_IMU, "RAW_IMU", extra.raw_imu),
    (mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, "SCALED_PRESSURE", extra.scaled_pressure),
    (mavlink.MAVLINK_MSG_ID_POWER_STATUS, "POWER_STATUS", extra.power_status),
    (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, "MISSION_CURRENT", extra.mission_current),
    (mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, "NAV_CONTROLLER_OUTPUT", extra.nav_controller_output),
    (mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, "SERVO_OUTPUT_RAW", extra.servo_output_raw),
    (mavlink.MAVLINK_MSG_ID_RC_CHANNELS, "RC_CHANNELS", extra.rc_channels),
    (apm.MAVLINK_MSG_ID_AHRS, "AHRS", extra.ahrs),
    (apm.MAVLINK_MSG_ID_EKF_STATUS_REPORT, "EKF_STATUS_REPORT", extra.ekf_status_report),
    (mavlink.MAVLINK_MSG_ID_VIBRATION, "VIBRATION", extra.vibration),
    (mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, "GPS_GLOBAL_ORIGIN", extra.gps_global_origin),
]
STREAM_INDEX = {mid: i for i, (mid, _, _) in enumerate(STREAMS)}
BUILDERS = [b for _, _, b in STREAMS]
NAMES = [n for _, n, _ in STREAMS]

# PX4's default rates in Hz (sim time) per link, the PX4 personality's streams; 0 = off by default but can be enabled
# with SET_MESSAGE_INTERVAL. Another personality passes its own table to StreamTable.
DEFAULT_RATES: dict[int, dict[str, float]] = {
    LINK_API: {
        "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "SYSTEM_TIME": 1.0, "GPS_RAW_INT": 5.0, "ATTITUDE": 50.0,
        "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 30.0, "GLOBAL_POSITION_INT": 50.0, "VFR_HUD": 0.0,
        "HIGHRES_IMU": 0.0, "ALTITUDE": 0.0, "BATTERY_STATUS": 0.5, "HOME_POSITION": 0.5, "EXTENDED_SYS_STATE": 5.0,
    },
    LINK_GCS: {
        "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0, "GPS_RAW_INT": 5.0, "ATTITUDE": 15.0,
        "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 1.0, "GLOBAL_POSITION_INT": 5.0, "VFR_HUD": 4.0,
        "HIGHRES_IMU": 0.0, "ALTITUDE": 1.0, "BATTERY_STATUS": 0.5, "HOME_POSITION": 0.5, "EXTENDED_SYS_STATE": 1.0,
    },
}  # fmt: skip


class StreamTable:
    """Periods and due times of every stream of every link of every vehicle: arrays of shape (B, L, S)."""

    def __init__(
        self,
        n_vehicles: int,
        frame_dt: float,
        heartbeat_period: float = 1.0,
        links: int = 2,
        t0: float = 0.0,
        default_rates: Mapping[int, Mapping[str, float]] = DEFAULT_RATES,
    ) -> None:
        self.frame_dt = frame_dt
        self.heartbeat_period = heartbeat_period
        self.links = links
        self.default = self.periods(default_rates)
        self.vehicle_default = np.broadcast_to(self.default, (n_vehicles, links, len(STREAMS))).copy()
        self.interval = self.vehicle_default.copy()
        # spread vehicles over the period (golden-ratio phases) so a frame's work is even
        self.phase = (np.arange(n_vehicles) * 0.6180339887) % 1.0
        self.aligned = np.array([name in BATCHED for name in NAMES])  # streams whose phases may be aligned
        # the low-rate batch-encodable streams of big fleets aligned (stream_phases.py)
        self.next_due = first_due(t0, self.interval, self.phase, self.aligned, frame_dt, n_vehicles)

    def periods(self, rates: Mapping[int, Mapping[str, float]]) -> np.ndarray:
        """(links, streams) periods in s of a rate table in Hz (0 or missing = off; HEARTBEAT at the table's period)."""
        default = np.full((self.links, len(STREAMS)), np.inf)
        for link in range(self.links):
            for name, hz in rates[link].items():
                if hz > 0:
                    default[link, NAMES.index(name)] = 1.0 / hz
        default[:, STREAM_INDEX[mavlink.MAVLINK_MSG_ID_HEARTBEAT]] = self.heartbeat_period
        periods: np.ndarray = np.maximum(default, self.frame_dt)
        return periods

    def set_defaults(self, vehicle: int, rates: Mapping[int, Mapping[str, float]], t: float = 0.0) -> None:
        """Give one vehicle its own default rates (a mixed fleet: each personality has its own streams)."""
        per = self.periods(rates)
        self.vehicle_default[vehicle] = per
        self.interval[vehicle] = per
        self.next_due[vehicle] = first_due(t, per, self.phase[vehicle], self.aligned, self.frame_dt, len(self.phase))

    def due(self, t: float) -> tuple[list[int], list[int], list[int]]:
        """Streams due at time t, as (vehicle, link, stream) index lists; advances their due times."""
        b, link, s = self.due_rows(t)
        return b.tolist(), link.tolist(), s.tolist()

    def due_rows(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`due` as int64 arrays (vehicle, link, stream), grouped by vehicle and link, streams in order."""
        if not (self.next_due.flags.c_contiguous and self.interval.flags.c_contiguous):
            self.next_due, self.interval = np.ascontiguousarray(self.next_due), np.ascontiguousarray(self.interval)
        nd = self.next_due.reshape(-1)  # a view: written back in place
        idx = np.flatnonzero(nd <= t + 1e-9)
        if idx.size:
            step = self.interval.reshape(-1)[idx]
            due = nd[idx] + step
            # a stream that fell behind (rate raised, loop overrun) restarts from now instead of bursting
            late = due <= t
            if late.any():
                due[late] = t + step[late]
            nd[idx] = due
        b, rest = np.divmod(idx, self.next_due.shape[1] * self.next_due.shape[2])
        link, s = np.divmod(rest, self.next_due.shape[2])
        return b, link, s

    def set_interval(self, vehicle: int, link: int, msg_id: int, interval_us: float, t: float) -> bool:
        s = STREAM_INDEX.get(msg_id)
        if s is None or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            period = float(self.vehicle_default[vehicle, link, s])
        elif interval_us < 0:
            if interval_us != -1:
                return False
            period = math.inf
        else:
            period = max(interval_us * 1e-6, self.frame_dt)
        self.interval[vehicle, link, s] = period
        self.next_due[vehicle, link, s] = next_on_grid(float(self.phase[vehicle]), period, t)
        return True

    def interval_us(self, vehicle: int, link: int, msg_id: int) -> int:
        s = STREAM_INDEX.get(msg_id)
        if s is None:
            return 0
        p = float(self.interval[vehicle, link, s])
        return -1 if not math.isfinite(p) else int(round(p * 1e6))
