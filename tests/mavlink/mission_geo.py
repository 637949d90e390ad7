"""What the MAVSDK mission client scripts (gRPC and native) share: a point north/east of home, a MissionItem there."""

from __future__ import annotations

import math
from typing import Any

M_PER_DEG = 111_195.0  # metres per degree of latitude (spherical Earth, as the scripts' checks assume)


def offset(lat0: float, lon0: float, north: float, east: float) -> tuple[float, float]:
    """Latitude and longitude ``north`` and ``east`` metres from (lat0, lon0)."""
    return lat0 + north / M_PER_DEG, lon0 + east / (M_PER_DEG * math.cos(math.radians(lat0)))


def mission_item(cls: Any, lat0: float, lon0: float, north: float, east: float, alt: float) -> Any:
    """A MAVSDK ``MissionItem`` (either binding's class) at 5 m/s, fly-through, no camera or vehicle action."""
    lat, lon = offset(lat0, lon0, north, east)
    return cls(lat, lon, alt, 5.0, True, math.nan, math.nan, cls.CameraAction.NONE, math.nan, math.nan, 1.0,
               math.nan, math.nan, cls.VehicleAction.NONE)  # fmt: skip
