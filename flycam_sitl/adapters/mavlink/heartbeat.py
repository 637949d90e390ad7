"""HEARTBEAT and AUTOPILOT_VERSION builders (identity of a PX4-like autopilot); STATUSTEXT is statustext.py."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.modes import FlightMode, base_mode, system_status

# PX4 v1.15.0 release, encoded as PX4 does: major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_OFFICIAL
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
UID_BASE = 0x46C5_0000_0000_0000  # "FC" + zeros; vehicle i gets UID_BASE + i + 1


def heartbeat(mode: FlightMode, armed: bool, failsafe: bool) -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        base_mode(mode, armed),
        mode.custom_mode,
        system_status(armed, failsafe),
        3,
    )


def autopilot_version(sysid: int, serial: int | None = None, capabilities: int = CAPABILITIES,
                      version: int = FLIGHT_SW_VERSION) -> mavlink.MAVLink_autopilot_version_message:  # fmt: skip
    """``serial`` (default: sysid) makes uid/uid2 distinct per vehicle; a fleet passes index + 1, since sysids repeat
    from one block of 250 vehicles to the next. ``capabilities``/``version``: another autopilot's (ArduCopter)."""
    n = sysid if serial is None else serial
    uid = UID_BASE + n
    uid2 = list(b"flycam-sitl" + n.to_bytes(2, "little") + bytes(5))[:18]
    return mavlink.MAVLink_autopilot_version_message(
        capabilities,
        version,
        0,
        0,
        0,
        list(b"flycamsi"),
        [0] * 8,
        [0] * 8,
        0,
        0,
        uid,
        uid2,
    )

