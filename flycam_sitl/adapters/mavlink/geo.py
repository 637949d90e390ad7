"""The one geodesy of the project: flat-earth projection between local NED offsets and WGS-84 lat/lon/alt.

Both sides use it: the vehicle (telemetry: GLOBAL_POSITION_INT, HOME_POSITION; offboard: *_GLOBAL_INT setpoints) and
the client (the agent places its autopilot's LOCAL_NED origin in the mission frame from HOME_POSITION). The
projection is the tangent plane at the reference point (equirectangular, spherical earth of the WGS-84 equatorial
radius): exact to millimetres over the few hundred metres a fleet spans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

EARTH_RADIUS = 6_378_137.0  # m (WGS-84 equatorial)
#: PX4 SITL's default home (Zurich): lat deg, lon deg, alt m AMSL. The fleet's geographic origin unless told otherwise.
DEFAULT_HOME: tuple[float, float, float] = (47.397742, 8.545594, 488.0)

FloatOrArray = TypeVar("FloatOrArray", float, NDArray[np.float64])


def offset_to_latlon(
    lat0: float, lon0: float, north: FloatOrArray, east: FloatOrArray
) -> tuple[FloatOrArray, FloatOrArray]:
    """Latitude and longitude (deg) of the point ``north``/``east`` metres from (lat0, lon0); floats or arrays."""
    lat = lat0 + np.degrees(north / EARTH_RADIUS)
    lon = lon0 + np.degrees(east / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return lat, lon


def latlon_to_offset(
    lat0: float, lon0: float, lat: FloatOrArray, lon: FloatOrArray
) -> tuple[FloatOrArray, FloatOrArray]:
    """North and east offsets (m) of (lat, lon) from (lat0, lon0): the inverse of ``offset_to_latlon``."""
    north = np.radians(lat - lat0) * EARTH_RADIUS
    east = np.radians(lon - lon0) * EARTH_RADIUS * math.cos(math.radians(lat0))
    return north, east


@dataclass(frozen=True)
class LocalFrame:
    """Fleet origin (lat0, lon0 in degrees, alt0 m AMSL) and this vehicle's spawn point (local origin) in it."""

    lat0: float
    lon0: float
    alt0: float
    north0: float = 0.0
    east0: float = 0.0

    def to_local(self, lat: float, lon: float, alt_amsl: float) -> tuple[float, float, float]:
        n, e = latlon_to_offset(self.lat0, self.lon0, lat, lon)
        return (float(n) - self.north0, float(e) - self.east0, self.alt0 - alt_amsl)
