"""Commands and setpoints for a PX4 or ArduPilot autopilot (COMMAND_LONG + COMMAND_ACK, PARAM_SET, setpoint stream).

Mode numbers, take-off parameters and the mode to arm in come from the link's flavour (:mod:`.flavour`, chosen from
HEARTBEAT.autopilot); ArduCopter's GUIDED is requested as ModeKind.OFFBOARD, its LOITER as HOLD.
PX4 conventions used (px4_custom_mode.h, commander): DO_SET_MODE param1 = CUSTOM_MODE_ENABLED (| SAFETY_ARMED),
param2 = main mode, param3 = sub mode; OFFBOARD = main 6 and is accepted only while a setpoint stream is present
(> ~1 s); NAV_TAKEOFF with NaN altitude climbs to MIS_TAKEOFF_ALT; loss of the setpoint stream for COM_OF_LOSS_T
makes the autopilot leave OFFBOARD for its failsafe (Hold by default in our SITL, COM_OBL_RC_ACT on PX4).
"""

from __future__ import annotations

import logging
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client.flavour import ModeKind, NoModeTable
from flycam_sitl.adapters.mavlink.client.link import F64, VehicleLink
from flycam_sitl.adapters.mavlink.client.setpoint_stream import Fields

log = logging.getLogger(__name__)

# SET_POSITION_TARGET_LOCAL_NED type_mask: use position, velocity, acceleration and yaw; ignore yaw rate only
TYPE_MASK_PVA_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE  # 2048
TYPE_MASK_POSITION_IGNORE = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
)  # fmt: skip
TYPE_MASK_POSITION_YAW = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)  # fmt: skip


class CommandFailed(RuntimeError):
    pass


def command(link: VehicleLink, cmd: int, *params: float, timeout: float = 0.5, retries: int = 4,
            accept_in_progress: bool = True) -> int:  # fmt: skip
    """Send COMMAND_LONG and wait for its COMMAND_ACK (retrying like MAVSDK); returns MAV_RESULT."""
    if link.sysid is None:
        raise CommandFailed("no vehicle yet")
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    for attempt in range(retries):
        link.acks.pop(cmd, None)
        link.conn.mav.command_long_send(link.sysid, link.compid, cmd, attempt, *p)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            link.poll(0.02)
            if cmd in link.acks:
                result = link.acks.pop(cmd)
                if result == mavlink.MAV_RESULT_IN_PROGRESS and accept_in_progress:
                    deadline = time.monotonic() + timeout
                    continue
                return result
    raise CommandFailed(f"command {cmd} not acknowledged by vehicle {link.sysid} after {retries} tries")


def require(result: int, what: str) -> None:
    if result != mavlink.MAV_RESULT_ACCEPTED:
        name = mavlink.enums["MAV_RESULT"][result].name if result in mavlink.enums["MAV_RESULT"] else str(result)
        raise CommandFailed(f"{what} refused: {name}")


def set_param(link: VehicleLink, name: str, value: float, timeout: float = 2.0) -> None:
    """PARAM_SET a REAL32 parameter and wait for the PARAM_VALUE echo."""
    assert link.sysid is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        link.params.pop(name, None)
        link.conn.mav.param_set_send(link.sysid, link.compid, name.encode(), float(value),
                                     mavlink.MAV_PARAM_TYPE_REAL32)  # fmt: skip
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            link.poll(0.02)
            if name in link.params:
                if abs(link.params[name] - value) > 1e-6 * max(1.0, abs(value)):
                    raise CommandFailed(f"parameter {name}: vehicle kept {link.params[name]} instead of {value}")
                return
    raise CommandFailed(f"parameter {name}: no PARAM_VALUE from vehicle {link.sysid}")


def set_message_rate(link: VehicleLink, msg_id: int, hz: float) -> int:
    """SET_MESSAGE_INTERVAL on this link: ``hz`` > 0 sets the rate, 0 stops the stream (interval -1)."""
    return command(link, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz if hz > 0 else -1.0)


def arm(link: VehicleLink) -> None:
    require(command(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), "arm")


def arm_for_takeoff(link: VehicleLink) -> None:
    """Select the flavour's take-off mode first if it has one (ArduCopter: GUIDED), then arm. PX4 has none, but a
    vehicle that landed after flying OFFBOARD reads OFFBOARD once disarmed (the user's last mode) and refuses to arm
    there without a setpoint stream: Hold first, as a PX4 client has to."""
    kind = link.tm.flavour.arm_mode
    if kind is None and link.tm.mode is ModeKind.OFFBOARD:
        kind = ModeKind.HOLD
    if kind is not None and link.tm.mode is not kind:
        set_mode(link, kind)
    arm(link)


def request_clock(link: VehicleLink, hz: float = 20.0) -> None:
    """Ask for SYSTEM_TIME at ``hz`` if the autopilot streams nothing unasked (ArduPilot): a time-stamp source for
    :class:`~.clock.VehicleClock` on a link that reads no other telemetry."""
    if link.tm.flavour.quiet_until_asked:
        require(set_message_rate(link, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, hz), "SYSTEM_TIME stream")


def takeoff(link: VehicleLink, altitude_m: float) -> None:
    """Climb to ``altitude_m`` above home the flavour's way (PX4: PARAM_SET MIS_TAKEOFF_ALT and NAV_TAKEOFF with
    param7 = the altitude AMSL from the vehicle's own HOME_POSITION, NaN without one; ArduCopter: NAV_TAKEOFF with
    the altitude in param7, no parameter). The altitude the vehicle announces (STATUSTEXT) lands in
    ``link.tm.announced_takeoff_alt``."""
    flavour = link.tm.flavour
    home = link.tm.home_lat_lon_alt
    link.tm.announced_takeoff_alt = None
    try:
        cmd_params = flavour.takeoff_command(altitude_m, None if home is None else home[2])
    except NoModeTable as exc:
        raise CommandFailed(str(exc)) from exc
    for name, value in flavour.takeoff_params(altitude_m):
        set_param(link, name, value)
    require(command(link, mavlink.MAV_CMD_NAV_TAKEOFF, *cmd_params), "takeoff")


def set_mode(link: VehicleLink, kind: ModeKind) -> None:
    """DO_SET_MODE to the flavour's mode of this kind (CUSTOM_MODE_ENABLED, | SAFETY_ARMED when armed)."""
    try:
        p2, p3 = link.tm.flavour.set_mode_params(kind)
    except NoModeTable as exc:
        raise CommandFailed(str(exc)) from exc
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if link.tm.armed else 0)
    if kind is not ModeKind.OFFBOARD:
        link.stream.stop()  # handed over: the repeater must not keep the vehicle in OFFBOARD
    require(command(link, mavlink.MAV_CMD_DO_SET_MODE, base, p2, p3), f"mode {kind.name} ({p2:g}.{p3:g})")


def offboard(link: VehicleLink) -> None:
    set_mode(link, ModeKind.OFFBOARD)


def hold(link: VehicleLink) -> None:
    set_mode(link, ModeKind.HOLD)


def hand_over(link: VehicleLink, land: bool = False) -> None:
    """Give the vehicle back to its autopilot: the hover that needs no RC (PX4 Hold, ArduCopter BRAKE), or LAND."""
    set_mode(link, ModeKind.LAND if land else ModeKind.HOLD)


def send_setpoint(link: VehicleLink, t_s: float, x: F64 | None, v: F64 | None = None,
                  a: F64 | None = None, yaw: float = 0.0, yaw_rate: float | None = None) -> None:  # fmt: skip
    """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED: position + velocity + acceleration + yaw (rad), and the
    yaw rate (rad/s) as feed-forward if given. ``x = None`` sends velocity + acceleration only (the autopilot
    anchors the reference at its own position when the setpoint arrives). ``t_s``: vehicle time continued across
    reboots (``Telemetry.t``), sent as the current boot's time_boot_ms."""
    assert link.sysid is not None
    if v is None or a is None:
        mask, v, a = TYPE_MASK_POSITION_YAW, np.zeros(3), np.zeros(3)
    else:
        mask = TYPE_MASK_PVA_YAW
    if x is None:
        mask |= TYPE_MASK_POSITION_IGNORE
        x = np.zeros(3)
    if yaw_rate is not None:
        mask &= ~mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    rate = 0.0 if yaw_rate is None else float(yaw_rate)
    vals = np.r_[x, v, a, yaw, rate]
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"refusing to send a non-finite setpoint {vals.tolist()}")
    t_boot_ms = int(max(link.clock.to_boot(t_s), 0.0) * 1000) & 0xFFFFFFFF
    fields: Fields = (t_boot_ms, mask, np.array(x, dtype=float), np.array(v, dtype=float), np.array(a, dtype=float),
                      float(yaw), rate)  # fmt: skip
    stream = link.stream
    with stream.lock:  # the repeater (apps/agent/repeater.py) sends on this link too
        send_fields(link, fields)
        stream.sent(time.monotonic(), fields, link.tm.x)


def send_fields(link: VehicleLink, f: Fields) -> None:
    """One SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED from its fields (the caller holds the stream's
    lock)."""
    assert link.sysid is not None
    t_boot_ms, mask, x, v, a, yaw, rate = f
    link.conn.mav.set_position_target_local_ned_send(
        t_boot_ms, link.sysid, link.compid, mavlink.MAV_FRAME_LOCAL_NED, mask,
        float(x[0]), float(x[1]), float(x[2]), float(v[0]), float(v[1]), float(v[2]),
        float(a[0]), float(a[1]), float(a[2]), float(yaw), float(rate),
    )
