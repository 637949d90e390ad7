"""ArduCopter's protocol tables: mode numbers (HEARTBEAT custom_mode), base_mode / system_status as ArduCopter SITL
sends them, and the REQUEST_DATA_STREAM groups with their SRx_* parameter names (ArduCopter/GCS_Mavlink.cpp).

Client code (the agent) uses these too, so they live in the adapter layer.
"""

from __future__ import annotations

import enum

from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mavlink


class CopterMode(enum.Enum):
    """ArduCopter flight modes (Mode::Number); value = custom_mode."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21


#: the modes this simulator flies; the others are known by number but refused
FLOWN = frozenset({CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LOITER,
                   CopterMode.RTL, CopterMode.LAND, CopterMode.BRAKE})  # fmt: skip
_BY_NUMBER = {m.value: m for m in CopterMode}


def copter_mode(number: int) -> CopterMode | None:
    """The ArduCopter mode with this custom_mode number (None: no such mode)."""
    return _BY_NUMBER.get(number)


def copter_mode_name(custom_mode: int) -> str:
    m = _BY_NUMBER.get(custom_mode)
    return m.name if m is not None else f"MODE{custom_mode}"


# ArduCopter SITL's HEARTBEAT base_mode, measured: 89 disarmed and 217 armed (CUSTOM_MODE_ENABLED | GUIDED_ENABLED |
# STABILIZE_ENABLED | MANUAL_INPUT_ENABLED, + SAFETY_ARMED), except 81 (no GUIDED_ENABLED) once an RTL has landed and
# disarmed (ArduCopter V4.7.0-dev, tests/data/reference/ardupilot/)
BASE_MODE_DISARMED = (
    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
)  # fmt: skip


def copter_base_mode(armed: bool, rtl_landed: bool = False) -> int:
    """HEARTBEAT base_mode; ``rtl_landed``: disarmed in RTL after its landing (81)."""
    if rtl_landed and not armed:
        return int(BASE_MODE_DISARMED & ~mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)
    return int(BASE_MODE_DISARMED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0))


def copter_system_status(booting: bool, failsafe: bool, landed: bool) -> int:
    """BOOT until initialised, CRITICAL in a failsafe, STANDBY while landed (armed or not), else ACTIVE."""
    if booting:
        return int(mavlink.MAV_STATE_BOOT)
    if failsafe:
        return int(mavlink.MAV_STATE_CRITICAL)
    return int(mavlink.MAV_STATE_STANDBY if landed else mavlink.MAV_STATE_ACTIVE)


class DataStream(enum.Enum):
    """REQUEST_DATA_STREAM req_stream_id (MAV_DATA_STREAM) -> SRx_ parameter suffix."""

    RAW_SENSORS = 1
    EXTENDED_STATUS = 2
    RC_CHANNELS = 3
    RAW_CONTROLLER = 4
    POSITION = 6
    EXTRA1 = 10
    EXTRA2 = 11
    EXTRA3 = 12

    @property
    def param_suffix(self) -> str:
        return _SUFFIX[self]


_SUFFIX = {
    DataStream.RAW_SENSORS: "RAW_SENS", DataStream.EXTENDED_STATUS: "EXT_STAT", DataStream.RC_CHANNELS: "RC_CHAN",
    DataStream.RAW_CONTROLLER: "RAW_CTRL", DataStream.POSITION: "POSITION", DataStream.EXTRA1: "EXTRA1",
    DataStream.EXTRA2: "EXTRA2", DataStream.EXTRA3: "EXTRA3",
}  # fmt: skip
ALL_STREAMS = 0  # MAV_DATA_STREAM_ALL

_M = mavlink
#: ArduCopter's stream groups, restricted to the messages the simulator builds (ATTITUDE_QUATERNION is in none)
STREAM_GROUPS: dict[DataStream, tuple[int, ...]] = {
    DataStream.RAW_SENSORS: (_M.MAVLINK_MSG_ID_RAW_IMU, _M.MAVLINK_MSG_ID_SCALED_PRESSURE),
    DataStream.EXTENDED_STATUS: (_M.MAVLINK_MSG_ID_SYS_STATUS, _M.MAVLINK_MSG_ID_POWER_STATUS,
                                 _M.MAVLINK_MSG_ID_MISSION_CURRENT, _M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                 _M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT),
    DataStream.POSITION: (_M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    DataStream.RC_CHANNELS: (_M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, _M.MAVLINK_MSG_ID_RC_CHANNELS),
    DataStream.RAW_CONTROLLER: (),
    DataStream.EXTRA1: (_M.MAVLINK_MSG_ID_ATTITUDE,),
    DataStream.EXTRA2: (_M.MAVLINK_MSG_ID_VFR_HUD,),
    DataStream.EXTRA3: (apm.MAVLINK_MSG_ID_AHRS, _M.MAVLINK_MSG_ID_SYSTEM_TIME, _M.MAVLINK_MSG_ID_BATTERY_STATUS,
                        apm.MAVLINK_MSG_ID_EKF_STATUS_REPORT, _M.MAVLINK_MSG_ID_VIBRATION),
}  # fmt: skip


def stream_param(link: int, stream: DataStream) -> str:
    """SRx_ parameter of a stream group on link x (SR0_ = the API link, SR1_ = the GCS link)."""
    return f"SR{link}_{stream.param_suffix}"
