"""Fence items (mission_type FENCE): checked while they are uploaded, as PX4's mavlink_mission does, and decoded into
areas of the vehicle's local frame for core/geofence.py.

Items: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (5001/5002, param1 = the polygon's vertex count, one
item per vertex, consecutive), NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION (5003/5004, param1 = radius in m) and
NAV_FENCE_RETURN_POINT (5000, stored, not used: PX4 ignores it too). Global frames only (GLOBAL, GLOBAL_INT and their
relative-altitude forms). A bad item ends the upload with a MISSION_ACK error: unknown command MAV_MISSION_UNSUPPORTED,
other frame MAV_MISSION_UNSUPPORTED_FRAME, vertex count < 3 MAV_MISSION_INVALID_PARAM1, latitude or longitude out
of range MAV_MISSION_INVALID_PARAM5_X / _PARAM6_Y; a polygon whose vertices do not come as a run of param1 items of
one command MAV_MISSION_INVALID_SEQUENCE. A circle's radius is not checked (PX4's mavlink_mission.cpp copies param1
as it comes): it is stored and downloaded as uploaded, and checked as PX4's geofence.cpp does, inside when the
squared distance is less than the squared radius, so a radius of 0 (MAVSDK sends ``Circle(Point(0, 0), 0)`` when
a client gives no circle) or NaN contains no point and a negative radius acts as its absolute value. PX4 drops an
inclusion area that does not contain home when it loads the fence (personality/px4/geofence.py): a radius-0
inclusion circle is dropped with "Geofence invalid, doesn't contain Home position"; a radius-0 exclusion circle is
kept and never breached.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.core.geofence import FenceAreas, polygon_areas

FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
POLY_IN = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
_POLYGONS = (POLY_IN, POLY_OUT)
_CIRCLES = (CIRCLE_IN, CIRCLE_OUT)
_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
})  # fmt: skip

Item: TypeAlias = mavlink.MAVLink_mission_item_int_message
ToLocal = Callable[[float, float], tuple[float, float]]  # (lat, lon) deg -> (north, east) m of the local frame


def check_item(it: Item) -> int:
    """A MAV_MISSION_RESULT for one uploaded fence item (MAV_MISSION_ACCEPTED when it is well formed)."""
    cmd = int(it.command)
    if cmd not in (RETURN_POINT, *_POLYGONS, *_CIRCLES):
        return int(mavlink.MAV_MISSION_UNSUPPORTED)
    if int(it.frame) not in _FRAMES:
        return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
    p1 = float(it.param1)
    if cmd in _POLYGONS and not (math.isfinite(p1) and p1 >= 3 and p1 == int(p1)):
        return int(mavlink.MAV_MISSION_INVALID_PARAM1)
    if not -90e7 <= int(it.x) <= 90e7:
        return int(mavlink.MAV_MISSION_INVALID_PARAM5_X)
    if not -180e7 <= int(it.y) <= 180e7:
        return int(mavlink.MAV_MISSION_INVALID_PARAM6_Y)
    return int(mavlink.MAV_MISSION_ACCEPTED)


def check_fence(items: Sequence[Item]) -> int:
    """A MAV_MISSION_RESULT for a complete fence upload: every polygon a run of param1 vertices of one command."""
    i = 0
    while i < len(items):
        cmd = int(items[i].command)
        if cmd in _POLYGONS:
            n = int(items[i].param1)
            run = items[i : i + n]
            if len(run) < n or any(int(r.command) != cmd or int(r.param1) != n for r in run):
                return int(mavlink.MAV_MISSION_INVALID_SEQUENCE)
            i += n
        else:
            i += 1
    return int(mavlink.MAV_MISSION_ACCEPTED)


@dataclass(frozen=True)
class Area:
    """One fence area in the local frame: a polygon (vertices (n, 2)) or a circle (centre (1, 2), radius)."""

    command: int
    points: NDArray[np.float64]
    radius: float = 0.0

    @property
    def inclusion(self) -> bool:
        return self.command in (POLY_IN, CIRCLE_IN)

    @property
    def is_circle(self) -> bool:
        return self.command in _CIRCLES


def decode_areas(items: Sequence[Item], to_local: ToLocal) -> list[Area]:
    """The areas of a checked fence upload (the return point is skipped)."""
    out: list[Area] = []
    i = 0
    while i < len(items):
        it = items[i]
        cmd = int(it.command)
        if cmd in _POLYGONS:
            n = int(it.param1)
            pts = [to_local(int(v.x) * 1e-7, int(v.y) * 1e-7) for v in items[i : i + n]]
            out.append(Area(cmd, np.array(pts, dtype=np.float64)))
            i += n
            continue
        if cmd in _CIRCLES:
            centre = np.array([to_local(int(it.x) * 1e-7, int(it.y) * 1e-7)], dtype=np.float64)
            out.append(Area(cmd, centre, float(it.param1)))
        i += 1
    return out


def pack(areas: Sequence[Area]) -> FenceAreas:
    """The areas in core/geofence.py's batched form."""
    polys = [a for a in areas if not a.is_circle]
    circles = [a for a in areas if a.is_circle]
    vertices, counts, poly_in = polygon_areas([a.points for a in polys], [a.inclusion for a in polys])
    centres = np.array([a.points[0] for a in circles], dtype=np.float64).reshape(-1, 2)
    # d^2 < r^2 as PX4: the sign of r does not matter and NaN contains nothing (0 here keeps the geometry finite)
    radii = np.nan_to_num(np.abs(np.array([a.radius for a in circles], dtype=np.float64)), nan=0.0)
    return FenceAreas(vertices, counts, poly_in, centres, radii, np.array([a.inclusion for a in circles], dtype=bool))
