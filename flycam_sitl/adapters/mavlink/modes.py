"""PX4 flight modes as MAVLink HEARTBEAT custom_mode / base_mode / system_status values (px4_custom_mode.h)."""

from __future__ import annotations

import enum

from pymavlink.dialects.v20 import common as mavlink

# PX4 main modes
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
# PX4 AUTO sub modes
SUB_READY = 1
SUB_TAKEOFF = 2
SUB_LOITER = 3
SUB_MISSION = 4
SUB_RTL = 5
SUB_LAND = 6
SUB_FOLLOW_TARGET = 8
# PX4 POSCTL sub modes
SUB_POSCTL_ORBIT = 1


class FlightMode(enum.Enum):
    """The PX4 modes this simulator flies; value = (main_mode, sub_mode)."""

    HOLD = (MAIN_AUTO, SUB_LOITER)
    TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
    LAND = (MAIN_AUTO, SUB_LAND)
    RTL = (MAIN_AUTO, SUB_RTL)
    MISSION = (MAIN_AUTO, SUB_MISSION)
    READY = (MAIN_AUTO, SUB_READY)
    OFFBOARD = (MAIN_OFFBOARD, 0)
    POSCTL = (MAIN_POSCTL, 0)
    ORBIT = (MAIN_POSCTL, SUB_POSCTL_ORBIT)
    FOLLOW = (MAIN_AUTO, SUB_FOLLOW_TARGET)
    ALTCTL = (MAIN_ALTCTL, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def label(self) -> str:
        return _LABELS[self]


_LABELS = {
    FlightMode.HOLD: "AUTO.LOITER (Hold)",
    FlightMode.TAKEOFF: "AUTO.TAKEOFF",
    FlightMode.LAND: "AUTO.LAND",
    FlightMode.RTL: "AUTO.RTL",
    FlightMode.MISSION: "AUTO.MISSION",
    FlightMode.READY: "AUTO.READY",
    FlightMode.OFFBOARD: "OFFBOARD",
    FlightMode.POSCTL: "POSCTL",
    FlightMode.ORBIT: "POSCTL.ORBIT",
    FlightMode.FOLLOW: "AUTO.FOLLOW_TARGET",
    FlightMode.ALTCTL: "ALTCTL",
}

_BY_PAIR = {m.value: m for m in FlightMode}

#: names of every PX4 mode (flown here or not), as the client side shows them
_AUTO_SUB_NAMES = {SUB_READY: "READY", SUB_TAKEOFF: "TAKEOFF", SUB_LOITER: "HOLD", SUB_MISSION: "MISSION",
                   SUB_RTL: "RTL", SUB_LAND: "LAND", SUB_FOLLOW_TARGET: "FOLLOW_TARGET"}  # fmt: skip
_MAIN_NAMES = {MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL", MAIN_POSCTL: "POSCTL", MAIN_ACRO: "ACRO",
               MAIN_OFFBOARD: "OFFBOARD", MAIN_STABILIZED: "STABILIZED"}  # fmt: skip


def px4_mode_name(custom_mode: int) -> str:
    """Short name of any PX4 custom_mode (HOLD, TAKEOFF, OFFBOARD, ...; else AUTO.<sub> / MODE<main>.<sub>)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == MAIN_AUTO:
        return _AUTO_SUB_NAMES.get(sub, f"AUTO.{sub}")
    if main == MAIN_POSCTL and sub == SUB_POSCTL_ORBIT:
        return "ORBIT"
    return _MAIN_NAMES.get(main, f"MODE{main}.{sub}")


def mode_from_main_sub(main: int, sub: int) -> FlightMode | None:
    """Mode for a DO_SET_MODE (main, sub) pair; None if PX4 has it but this simulator does not fly it."""
    if main != MAIN_AUTO and (main, sub) not in _BY_PAIR:
        sub = 0  # the sub mode of a main mode without sub modes here is ignored
    return _BY_PAIR.get((main, sub))


def mode_from_custom(custom_mode: int) -> FlightMode | None:
    return mode_from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def base_mode(mode: FlightMode, armed: bool) -> int:
    """PX4's HEARTBEAT base_mode: CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed, plus the PX4 flavour flags."""
    bm = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        bm |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    main = mode.value[0]
    if main in (MAIN_AUTO, MAIN_OFFBOARD):
        bm |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        bm |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif main in (MAIN_POSCTL, MAIN_ALTCTL):
        bm |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if main == MAIN_POSCTL:
            bm |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    return int(bm)


def system_status(armed: bool, failsafe: bool) -> int:
    if failsafe:
        return int(mavlink.MAV_STATE_CRITICAL)
    return int(mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY)
