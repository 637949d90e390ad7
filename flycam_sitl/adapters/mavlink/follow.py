"""FOLLOW_TARGET (msg 144) from a ground station: decoded and validated into a target fix in the vehicle's local NED.

A fix has the target's position (lat/lon 1e7 deg, alt m AMSL in the message) and, when the message says so in
``est_capabilities`` (bit 1 = velocity), its NED velocity. Anything non-finite or out of range makes the whole
message invalid (``FollowTargetError``); it is never partly applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.geo import LocalFrame

EST_POS = 1  # est_capabilities bits (FOLLOW_TARGET)
EST_VEL = 2
MAX_SPEED = 100.0  # m/s: a faster target is a malformed message
MAX_ALT = 10_000.0  # m AMSL (and -500 m)

Vec3 = tuple[float, float, float]


class FollowTargetError(ValueError):
    """A malformed FOLLOW_TARGET; the text says which field."""


@dataclass(frozen=True)
class TargetFix:
    """One target report in the vehicle's local NED frame; ``velocity`` None when the sender has none."""

    position: Vec3
    velocity: Vec3 | None


def decode_follow_target(msg: mavlink.MAVLink_follow_target_message, frame: LocalFrame) -> TargetFix:
    lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, float(msg.alt)
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise FollowTargetError(f"lat/lon {lat:g}/{lon:g} out of range")
    if not -500.0 <= alt <= MAX_ALT:  # False for NaN
        raise FollowTargetError(f"alt {alt:g} not finite or out of range")
    position = frame.to_local(lat, lon, alt)
    velocity: Vec3 | None = None
    if msg.est_capabilities & EST_VEL:
        vx, vy, vz = (float(x) for x in msg.vel[:3])
        if not all(math.isfinite(x) and abs(x) <= MAX_SPEED for x in (vx, vy, vz)):
            raise FollowTargetError("velocity not finite or beyond 100 m/s")
        velocity = (vx, vy, vz)
    return TargetFix(position, velocity)
