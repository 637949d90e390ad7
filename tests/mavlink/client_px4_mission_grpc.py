"""MAVSDK's mission and mission_raw flows with gRPC MAVSDK-Python (mavsdk_grpc + bundled mavsdk_server); prints one
JSON line. Run as a subprocess by test_px4_mission_clients.py: ``python client_px4_mission_grpc.py UDP GRPC``."""

from __future__ import annotations

import asyncio
import json
import math
import sys

from mavsdk_grpc import System
from mavsdk_grpc.mission import MissionItem, MissionPlan
from mavsdk_grpc.mission_raw import MissionItem as RawItem

M_PER_DEG = 111_195.0


async def first(gen):  # type: ignore[no-untyped-def]
    async for x in gen:
        return x


def item(lat0: float, lon0: float, north: float, east: float, alt: float) -> MissionItem:
    lat = lat0 + north / M_PER_DEG
    lon = lon0 + east / (M_PER_DEG * math.cos(math.radians(lat0)))
    return MissionItem(lat, lon, alt, 5.0, True, math.nan, math.nan, MissionItem.CameraAction.NONE, math.nan,
                       math.nan, 1.0, math.nan, math.nan, MissionItem.VehicleAction.NONE)


async def fly(udp: int, grpc_port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://0.0.0.0:{udp}")
    try:
        async for st in drone.core.connection_state():
            if st.is_connected:
                break
        async for h in drone.telemetry.health():
            if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
                break
        home = await first(drone.telemetry.home())
        lat0, lon0 = home.latitude_deg, home.longitude_deg
        plan = MissionPlan([item(lat0, lon0, 10.0, 0.0, 5.0), item(lat0, lon0, 10.0, 10.0, 5.0)])
        await drone.action.set_return_to_launch_altitude(8.0)
        await drone.mission.set_return_to_launch_after_mission(True)
        await drone.mission.upload_mission(plan)
        out["downloaded"] = len((await drone.mission.download_mission()).mission_items)
        await drone.action.arm()
        await drone.mission.start_mission()
        async for p in drone.mission.mission_progress():
            if p.current >= 1:
                break
        await drone.mission.pause_mission()
        async for fm in drone.telemetry.flight_mode():
            if "HOLD" in fm.name:
                out["paused_mode"] = fm.name
                break
        await asyncio.sleep(1.0)
        await drone.mission.start_mission()
        async for p in drone.mission.mission_progress():
            if p.current == p.total:
                out["progress"] = [p.current, p.total]
                break
        out["finished"] = await drone.mission.is_mission_finished()
        async for armed in drone.telemetry.armed():
            if not armed:
                break
        pv = await first(drone.telemetry.position_velocity_ned())
        out["final_home_distance"] = math.hypot(pv.position.north_m, pv.position.east_m)
        await drone.mission.clear_mission()
        x0, y0 = int(lat0 * 1e7), int(lon0 * 1e7)
        y1 = int((lon0 + 6.0 / (M_PER_DEG * math.cos(math.radians(lat0)))) * 1e7)
        await drone.mission_raw.upload_mission([
            RawItem(0, 6, 22, 1, 1, 0.0, 0.0, 0.0, math.nan, x0, y0, 4.0, 0),
            RawItem(1, 6, 16, 0, 1, 0.0, 1.0, 0.0, math.nan, x0, y1, 4.0, 0),
            RawItem(2, 6, 21, 0, 1, 0.0, 0.0, 0.0, math.nan, x0, y1, 0.0, 0)])  # fmt: skip
        out["raw_downloaded"] = [i.command for i in await drone.mission_raw.download_mission()]
        await drone.action.arm()
        await drone.mission_raw.start_mission()
        async for p in drone.mission_raw.mission_progress():
            if p.current >= 2:
                break
        async for armed in drone.telemetry.armed():
            if not armed:
                break
        pv = await first(drone.telemetry.position_velocity_ned())
        out["raw_final"] = [pv.position.north_m, pv.position.east_m, pv.position.down_m]
    finally:
        drone._stop_mavsdk_server()
    return out


def main() -> None:
    out = asyncio.run(asyncio.wait_for(fly(int(sys.argv[1]), int(sys.argv[2])), 180))
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
