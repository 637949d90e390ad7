"""MAVSDK's geofence flow with gRPC MAVSDK-Python (mavsdk_grpc + bundled mavsdk_server); prints one JSON line.

Run as a subprocess by test_px4_geofence_clients.py: ``python client_px4_geofence_grpc.py UDP_PORT GRPC_PORT``.
The flow of MAVSDK-Python's examples/geofence.py (home, a polygon of +-0.0001 deg around it) with the GeofenceData
API of mavsdk_grpc 4 (and an inclusion circle), then: download, fly out of the polygon with goto (GF_ACTION Hold by
default), see PX4's STATUSTEXT, clear, download again.
"""

from __future__ import annotations

import asyncio
import math
import sys

from grpc_client import autopilot, first, print_result
from mavsdk_grpc import System
from mavsdk_grpc.geofence import Circle, FenceType, GeofenceData, Point, Polygon

M_PER_DEG = 111_195.0


async def texts(drone: System, seen: list[str]) -> None:
    async for st in drone.telemetry.status_text():
        seen.append(st.text)


async def run(udp: int, grpc_port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    seen: list[str] = []
    async with autopilot(udp, grpc_port) as (drone, _):
        listener = asyncio.ensure_future(texts(drone, seen))
        home = await first(drone.telemetry.home())
        lat, lon = home.latitude_deg, home.longitude_deg
        points = [Point(lat - 0.0001, lon - 0.0001), Point(lat + 0.0001, lon - 0.0001),
                  Point(lat + 0.0001, lon + 0.0001), Point(lat - 0.0001, lon + 0.0001)]  # fmt: skip
        polygon = Polygon(points, FenceType.INCLUSION)
        circle = Circle(Point(lat, lon), 50.0, FenceType.INCLUSION)
        await drone.geofence.upload_geofence(GeofenceData([polygon], [circle]))
        down = await drone.geofence.download_geofence()
        out["downloaded"] = [len(down.polygons), len(down.circles), len(down.polygons[0].points)]
        await drone.action.arm()
        await drone.action.set_takeoff_altitude(3.0)
        await drone.action.takeoff()
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.position.down_m < -2.7:
                break
        east = 20.0 / (M_PER_DEG * math.cos(math.radians(lat)))  # 20 m east: the polygon ends at 7.5 m
        await drone.action.goto_location(lat, lon + east, home.absolute_altitude_m + 3.0, 0.0)
        for _ in range(200):
            if any("Geofence violation" in t for t in seen):
                break
            await asyncio.sleep(0.05)
        await asyncio.sleep(2.0)
        pv = await first(drone.telemetry.position_velocity_ned())
        out["stopped_east"] = pv.position.east_m
        out["mode"] = (await first(drone.telemetry.flight_mode())).name
        out["texts"] = [t for t in seen if "eofence" in t or "Failsafe" in t]
        await drone.action.land()
        await drone.geofence.clear_geofence()
        after = await drone.geofence.download_geofence()
        out["after_clear"] = [len(after.polygons), len(after.circles)]
        listener.cancel()
    return out


if __name__ == "__main__":
    print_result(run(int(sys.argv[1]), int(sys.argv[2])), 150)
