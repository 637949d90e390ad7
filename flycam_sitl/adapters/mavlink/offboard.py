"""Offboard setpoints: type_mask decoding of SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET, with validation.

The result is a typed ``OffboardTarget`` in the world NED frame; apps/sitl turns it into a core Setpoint row.
Semantics (PX4 flavour):
- per axis: a commanded position is the reference; an axis without position (velocity and/or acceleration only, or
  nothing) has its position reference re-anchored at the vehicle's position on every update and moved with the
  velocity in between; velocity and acceleration are feed-forwards (zero when ignored).
- yaw ignored and yaw rate given -> heading integrates yaw_rate; both ignored -> keep the current heading.
- frames: LOCAL_NED (1), LOCAL_OFFSET_NED (7, position relative to the vehicle), BODY_NED (8, velocity/acceleration
  rotated by the vehicle's heading), BODY_OFFSET_NED (9, both). Others are refused.
- FORCE_SET (bit 9) is refused, as PX4 does; with ``force_set_ok`` (ArduCopter's GCS_Mavlink.cpp) only together
  with an acceleration (force inputs are not supported), else ignored.
- SET_ATTITUDE_TARGET: attitude quaternion (+ optional body-rate feed-forward) + thrust, or body rates + thrust.
Any non-finite or out-of-range field makes the whole message invalid: it is refused, never partly applied.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.geo import LocalFrame
from flycam_sitl.core.so3 import rotate_z

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK)
PX_IGNORE, PY_IGNORE, PZ_IGNORE = 1, 2, 4
VX_IGNORE, VY_IGNORE, VZ_IGNORE = 8, 16, 32
AX_IGNORE, AY_IGNORE, AZ_IGNORE = 64, 128, 256
FORCE_SET = 512
YAW_IGNORE = 1024
YAW_RATE_IGNORE = 2048
POS_MASK = PX_IGNORE | PY_IGNORE | PZ_IGNORE
VEL_MASK = VX_IGNORE | VY_IGNORE | VZ_IGNORE
ACC_MASK = AX_IGNORE | AY_IGNORE | AZ_IGNORE

# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK)
ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE_ATT = 1, 2, 4
THRUST_BODY_SET = 32
THROTTLE_IGNORE = 64
ATTITUDE_IGNORE = 128
RATES_MASK = ROLL_RATE_IGNORE | PITCH_RATE_IGNORE | YAW_RATE_IGNORE_ATT

FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
FRAME_LOCAL_OFFSET_NED = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
FRAME_BODY_NED = mavlink.MAV_FRAME_BODY_NED
FRAME_BODY_OFFSET_NED = mavlink.MAV_FRAME_BODY_OFFSET_NED
SUPPORTED_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)


@dataclass(frozen=True)
class Limits:
    """Validation bounds: anything outside is a malformed setpoint."""

    position: float = 10_000.0  # m from home
    velocity: float = 50.0  # m/s
    acceleration: float = 50.0  # m/s^2
    yaw_rate: float = 20.0  # rad/s
    body_rate: float = 30.0  # rad/s


LIMITS = Limits()

KIND_POSITION = "position"  # position (+ velocity, acceleration feed-forward)
KIND_VELOCITY = "velocity"  # velocity (+ acceleration), position re-anchored
KIND_ACCELERATION = "acceleration"  # acceleration only, velocity and position re-anchored
KIND_ATTITUDE = "attitude"
KIND_RATES = "rates"


@dataclass(frozen=True)
class OffboardTarget:
    """A validated offboard target in world NED. Unused vectors are zeros; ``yaw``/``yaw_rate`` None = not given."""

    kind: str
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pos_used: tuple[bool, bool, bool] = (False, False, False)  # axes whose position is commanded
    has_velocity: bool = False
    has_acceleration: bool = False
    yaw: float | None = None
    yaw_rate: float | None = None
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # attitude kinds: w, x, y, z
    body_rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thrust: float = 0.0  # normalized 0..1


class SetpointError(ValueError):
    """A malformed setpoint; the text says which field."""


def _finite(name: str, values: tuple[float, ...], bound: float) -> None:
    for v in values:
        if not -bound <= v <= bound:  # False for NaN too
            if not math.isfinite(v):
                raise SetpointError(f"{name} not finite")
            raise SetpointError(f"{name} {v:g} beyond {bound:g}")


Pose = Callable[[], tuple[tuple[float, float, float], float]]


def decode_position_target(
    msg: mavlink.MAVLink_set_position_target_local_ned_message,
    pose: Pose,
    limits: Limits = LIMITS,
    force_set_ok: bool = False,
) -> OffboardTarget:
    """Decode and validate; ``pose()`` -> (current local position, current yaw), called only for offset/body frames.
    ``force_set_ok``: the FORCE_SET bit is refused only with an acceleration (ArduCopter), else always (PX4)."""
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if frame not in SUPPORTED_FRAMES:
        raise SetpointError(f"coordinate_frame {frame} not supported")
    if mask & FORCE_SET and not (force_set_ok and (mask & ACC_MASK) == ACC_MASK):
        raise SetpointError("FORCE_SET with an acceleration not supported" if force_set_ok else
                            "FORCE_SET not supported")  # fmt: skip
    pos_used = (not mask & PX_IGNORE, not mask & PY_IGNORE, not mask & PZ_IGNORE)
    vel_used = (not mask & VX_IGNORE, not mask & VY_IGNORE, not mask & VZ_IGNORE)
    acc_used = (not mask & AX_IGNORE, not mask & AY_IGNORE, not mask & AZ_IGNORE)
    any_pos = (mask & POS_MASK) != POS_MASK
    any_vel = (mask & VEL_MASK) != VEL_MASK
    any_acc = (mask & ACC_MASK) != ACC_MASK
    if not (any_pos or any_vel or any_acc):
        raise SetpointError(f"type_mask {mask}: no position, velocity or acceleration")
    pos = (msg.x if pos_used[0] else 0.0, msg.y if pos_used[1] else 0.0, msg.z if pos_used[2] else 0.0)
    vel = (msg.vx if vel_used[0] else 0.0, msg.vy if vel_used[1] else 0.0, msg.vz if vel_used[2] else 0.0)
    acc = (msg.afx if acc_used[0] else 0.0, msg.afy if acc_used[1] else 0.0, msg.afz if acc_used[2] else 0.0)
    _finite("position", pos, limits.position)
    _finite("velocity", vel, limits.velocity)
    _finite("acceleration", acc, limits.acceleration)
    yaw: float | None = None
    yaw_rate: float | None = None
    if not mask & YAW_IGNORE:
        yaw = float(msg.yaw)
        _finite("yaw", (yaw,), 100.0)
        yaw = math.remainder(yaw, 2 * math.pi)
    if not mask & YAW_RATE_IGNORE:
        yaw_rate = float(msg.yaw_rate)
        _finite("yaw_rate", (yaw_rate,), limits.yaw_rate)
    if frame != FRAME_LOCAL_NED:
        current_position, current_yaw = pose()
        if frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
            if any_vel and not all(vel_used[:2]) and any(vel_used[:2]):
                raise SetpointError("body frame needs both horizontal velocity axes")
            vel = rotate_z(vel, current_yaw)
            acc = rotate_z(acc, current_yaw)
        if frame in (FRAME_LOCAL_OFFSET_NED, FRAME_BODY_OFFSET_NED) and any_pos:
            off = rotate_z(pos, current_yaw) if frame == FRAME_BODY_OFFSET_NED else pos
            pos = (current_position[0] + off[0], current_position[1] + off[1], current_position[2] + off[2])
            _finite("position", pos, limits.position)
    if all(pos_used):
        kind = KIND_POSITION
    elif any_vel or any_pos:
        kind = KIND_VELOCITY
    else:
        kind = KIND_ACCELERATION
    return OffboardTarget(kind, pos, vel, acc, pos_used, any_vel, any_acc, yaw, yaw_rate)


GLOBAL_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)  # fmt: skip


def decode_global_target(
    msg: mavlink.MAVLink_set_position_target_global_int_message,
    pose: Pose,
    frame_of: LocalFrame,
    limits: Limits = LIMITS,
    force_set_ok: bool = False,
) -> OffboardTarget:
    """SET_POSITION_TARGET_GLOBAL_INT: lat/lon (degE7) and altitude (AMSL for GLOBAL_INT, above home for the
    relative/terrain frames: the ground is flat at home altitude) -> a local target; same type_mask semantics."""
    frame = int(msg.coordinate_frame)
    if frame not in GLOBAL_FRAMES:
        raise SetpointError(f"coordinate_frame {frame} not supported")
    lat, lon, alt = int(msg.lat_int) * 1e-7, int(msg.lon_int) * 1e-7, float(msg.alt)
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise SetpointError("lat/lon out of range")
    _finite("altitude", (alt,), limits.position)
    amsl = alt if frame == mavlink.MAV_FRAME_GLOBAL_INT else frame_of.alt0 + alt
    n, e, d = frame_of.to_local(lat, lon, amsl)
    local = mavlink.MAVLink_set_position_target_local_ned_message(
        msg.time_boot_ms, msg.target_system, msg.target_component, FRAME_LOCAL_NED, msg.type_mask, n, e, d,
        msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz, msg.yaw, msg.yaw_rate,
    )  # fmt: skip
    return decode_position_target(local, pose, limits, force_set_ok)


def decode_attitude_target(msg: mavlink.MAVLink_set_attitude_target_message, limits: Limits = LIMITS) -> OffboardTarget:
    mask = int(msg.type_mask)
    if mask & THROTTLE_IGNORE:
        raise SetpointError("thrust ignored: not supported")
    if mask & THRUST_BODY_SET:
        raise SetpointError("thrust_body not supported")
    thrust = float(msg.thrust)
    if not math.isfinite(thrust) or not (0.0 <= thrust <= 1.0):
        raise SetpointError(f"thrust {thrust:g} outside [0, 1]")
    rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
    rate_used = [not (mask & ROLL_RATE_IGNORE), not (mask & PITCH_RATE_IGNORE), not (mask & YAW_RATE_IGNORE_ATT)]
    rates = tuple(r if u else 0.0 for r, u in zip(rates, rate_used, strict=True))  # type: ignore[assignment]
    _finite("body rates", rates, limits.body_rate)
    if mask & ATTITUDE_IGNORE:
        if not any(rate_used):
            raise SetpointError("attitude and all body rates ignored")
        return OffboardTarget(kind=KIND_RATES, body_rates=rates, thrust=thrust)
    q = tuple(float(v) for v in msg.q)
    _finite("quaternion", q, 10.0)
    n = math.sqrt(sum(v * v for v in q))
    if not (0.5 < n < 1.5):
        raise SetpointError(f"quaternion norm {n:g} not ~1")
    qn = tuple(v / n for v in q)
    return OffboardTarget(kind=KIND_ATTITUDE, quaternion=qn, body_rates=rates, thrust=thrust)  # type: ignore[arg-type]
