"""MAVSDK's geofence upload, download and clear with the native binding (mavsdk 4.x); prints one JSON line.

Run as a subprocess by test_px4_geofence_clients.py: ``python client_px4_geofence_native.py PORT``. A polygon of
+-0.0001 deg around home (as MAVSDK-Python's examples/geofence.py) and an exclusion circle; then a fence with a
polygon of 2 points, which PX4 refuses.
"""

from __future__ import annotations

import json
import sys

from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, GeofenceError, Point, Polygon
from mavsdk.plugins.telemetry import Telemetry
from native_client import first_autopilot, until


def main() -> None:
    port = int(sys.argv[1])
    out: dict[str, object] = {}
    m, s = first_autopilot(port, 10.0)
    tel, fence = Telemetry(s), Geofence(s)
    until(lambda: (lambda h: h.is_global_position_ok and h.is_home_position_ok)(tel.health()), 10, "health")
    home = tel.home()
    lat, lon = home.latitude_deg, home.longitude_deg
    points = [Point(lat - 0.0001, lon - 0.0001), Point(lat + 0.0001, lon - 0.0001),
              Point(lat + 0.0001, lon + 0.0001), Point(lat - 0.0001, lon + 0.0001)]  # fmt: skip
    exclusion = Circle(Point(lat + 0.0003, lon), 5.0, FenceType.EXCLUSION)
    fence.upload_geofence(GeofenceData([Polygon(points, FenceType.INCLUSION)], [exclusion]))
    down = fence.download_geofence()
    out["downloaded"] = [len(down.polygons), len(down.circles), len(down.polygons[0].points)]
    out["circle_radius"] = down.circles[0].radius
    try:
        fence.upload_geofence(GeofenceData([Polygon(points[:2], FenceType.INCLUSION)], []))
        out["bad_upload"] = "accepted"
    except GeofenceError as exc:
        out["bad_upload"] = str(exc)
    out["after_bad"] = len(fence.download_geofence().polygons)  # the stored fence stays
    fence.clear_geofence()
    after = fence.download_geofence()
    out["after_clear"] = [len(after.polygons), len(after.circles)]
    print(json.dumps(out), flush=True)
    m.destroy()


if __name__ == "__main__":
    main()
