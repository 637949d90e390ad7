"""PX4's RTL altitudes and descent speeds (navigator rtl.cpp / rtl_direct.cpp, FlightTaskAuto's landing slow-down),
as pure functions of the distances and the parameters (written independently)."""

from __future__ import annotations

import math
from collections.abc import Mapping


def return_altitude(distance: float, altitude: float, p: Mapping[str, float]) -> float:
    """The altitude above home at which RTL flies home from ``distance`` m out, now at ``altitude`` m.

    RTL_CONE_ANG > 0 (the default 45 deg): over home (within NAV_ACC_RAD) twice the distance; within RTL_MIN_DIST the
    height the cone of that half-angle over home needs, at most RTL_RETURN_ALT; further out RTL_RETURN_ALT; never below
    twice NAV_ACC_RAD outside the acceptance radius. RTL_CONE_ANG 0: RTL_RETURN_ALT. Never lower than now (no descent
    first), never above RTL_RETURN_ALT unless already higher."""
    top = p["RTL_RETURN_ALT"]
    cone = p["RTL_CONE_ANG"]
    if cone <= 0:
        return max(altitude, top)
    acc = p["NAV_ACC_RAD"]
    alt = top
    if distance <= acc:
        alt = 2.0 * distance
    else:
        if distance <= p["RTL_MIN_DIST"]:
            half = math.radians(min(max(cone, 1.0), 89.0))
            alt = min(distance / math.tan(half), alt)
        alt = max(alt, 2.0 * acc)
    return min(max(alt, altitude), max(top, altitude))


def descent_speed(altitude: float, p: Mapping[str, float]) -> float:
    """The descent speed limit of an AUTO landing ``altitude`` m above home: MPC_Z_V_AUTO_DN above MPC_LAND_ALT1,
    MPC_LAND_SPEED below MPC_LAND_ALT2, linear in between (PX4's ``math::gradual``)."""
    fast, slow = p["MPC_Z_V_AUTO_DN"], p["MPC_LAND_SPEED"]
    lo, hi = p["MPC_LAND_ALT2"], p["MPC_LAND_ALT1"]
    if hi <= lo:  # no band: the slow speed below MPC_LAND_ALT2
        return fast if altitude >= lo else slow
    if altitude >= hi:
        return fast
    if altitude <= lo:
        return slow
    return slow + (fast - slow) * (altitude - lo) / (hi - lo)
