"""Builders of the messages a GCS expects from ArduPilot (and TIMESYNC requests): RAW_IMU, SCALED_PRESSURE,
POWER_STATUS, MISSION_CURRENT, NAV_CONTROLLER_OUTPUT, SERVO_OUTPUT_RAW, RC_CHANNELS, AHRS, EKF_STATUS_REPORT,
VIBRATION, GPS_GLOBAL_ORIGIN. Same signature as the builders of telemetry.py, which lists them in its stream table.

AHRS and EKF_STATUS_REPORT are ardupilotmega-dialect messages; the link packs them with their own CRC extra, so a
client with the ardupilotmega dialect (pymavlink's mavutil default, MAVProxy, QGroundControl) decodes them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mavlink

if TYPE_CHECKING:
    from flycam_sitl.adapters.mavlink.telemetry import Snapshot, VehicleView

G_MG = 1000.0 / 9.80665  # m/s^2 -> milli-g
#: EKF_STATUS_REPORT flags of a healthy EKF using GPS: attitude, horizontal/vertical velocity, relative and absolute
#: horizontal position, absolute vertical position, predicted relative/absolute horizontal position
EKF_HEALTHY = (apm.EKF_ATTITUDE | apm.EKF_VELOCITY_HORIZ | apm.EKF_VELOCITY_VERT | apm.EKF_POS_HORIZ_REL
               | apm.EKF_POS_HORIZ_ABS | apm.EKF_POS_VERT_ABS | apm.EKF_PRED_POS_HORIZ_REL
               | apm.EKF_PRED_POS_HORIZ_ABS)  # fmt: skip


def _i16(v: float) -> int:
    return int(max(-32767.0, min(32767.0, round(v)))) if math.isfinite(v) else 0


def _pressure_hpa(alt_m: float) -> float:
    return 1013.25 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588 if alt_m < 40000 else 0.0


def timesync_request(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_timesync_message(0, s.time_usec * 1000)


def raw_imu(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    a, w = s.accel[b], s.omega[b]
    return mavlink.MAVLink_raw_imu_message(
        s.time_usec, _i16(a[0] * G_MG), _i16(a[1] * G_MG), _i16(a[2] * G_MG),
        _i16(w[0] * 1000), _i16(w[1] * 1000), _i16(w[2] * 1000), 210, 0, 420, 0, 2500,
    )  # fmt: skip


def scaled_pressure(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_scaled_pressure_message(s.time_boot_ms, _pressure_hpa(s.alt_mm[b] * 1e-3), 0.0, 2500, 0)


def power_status(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_power_status_message(5000, 0, mavlink.MAV_POWER_STATUS_BRICK_VALID)


def mission_current(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return v.mission_current()


def nav_controller_output(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    roll, pitch, _ = s.euler[b]
    hdg = s.hdg_cdeg[b] // 100
    return mavlink.MAVLink_nav_controller_output_message(
        math.degrees(roll), math.degrees(pitch), hdg, hdg, 0, 0.0, 0.0, 0.0
    )


def _flying(v: VehicleView) -> bool:
    return bool(v.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND)


def servo_output_raw(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    pwm = [1500 if _flying(v) else 1000] * 4 + [0] * 12
    return mavlink.MAVLink_servo_output_raw_message(s.time_usec & 0xFFFFFFFF, 0, *pwm)


def rc_channels(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    """No RC receiver: every channel at its trim, throttle low, rssi 0."""
    chans = [1500, 1500, 1000, 1500] + [0] * 14
    return mavlink.MAVLink_rc_channels_message(s.time_boot_ms, 4, *chans, 0)


def ahrs(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return apm.MAVLink_ahrs_message(0.0, 0.0, 0.0, 0.0, 0.0, 0.002, 0.003)


def ekf_status_report(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return apm.MAVLink_ekf_status_report_message(EKF_HEALTHY, 0.02, 0.01, 0.02, 0.03, 0.0, 0.0)


def vibration(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_vibration_message(s.time_usec, 0.01, 0.01, 0.01, 0, 0, 0)


def gps_global_origin(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_gps_global_origin_message(s.home_lat_e7[b], s.home_lon_e7[b], s.home_alt_mm[b], s.time_usec)
