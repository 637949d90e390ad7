"""MAVSDK's mission and mission_raw flows with gRPC MAVSDK-Python (mavsdk_grpc + bundled mavsdk_server); prints one
JSON line. Run as a subprocess by test_px4_mission_clients.py: ``python client_px4_mission_grpc.py UDP GRPC``."""

from __future__ import annotations

import asyncio
import math
import sys

from grpc_client import autopilot, disarmed, first, mode_containing, print_result
from mavsdk_grpc.mission import MissionItem, MissionPlan
from mavsdk_grpc.mission_raw import MissionItem as RawItem
from mission_geo import M_PER_DEG, mission_item


def item(lat0: float, lon0: float, north: float, east: float, alt: float) -> MissionItem:
    return mission_item(MissionItem, lat0, lon0, north, east, alt)  # type: ignore[no-any-return]


async def fly(udp: int, grpc_port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    async with autopilot(udp, grpc_port) as (drone, _):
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
        out["paused_mode"] = await mode_containing(drone, "HOLD")
        await asyncio.sleep(1.0)
        await drone.mission.start_mission()
        async for p in drone.mission.mission_progress():
            if p.current == p.total:
                out["progress"] = [p.current, p.total]
                break
        out["finished"] = await drone.mission.is_mission_finished()
        await disarmed(drone)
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
        await disarmed(drone)
        pv = await first(drone.telemetry.position_velocity_ned())
        out["raw_final"] = [pv.position.north_m, pv.position.east_m, pv.position.down_m]
    return out


if __name__ == "__main__":
    print_result(fly(int(sys.argv[1]), int(sys.argv[2])), 180)
