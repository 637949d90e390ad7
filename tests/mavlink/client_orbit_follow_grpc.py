"""DO_ORBIT and follow-me with the gRPC MAVSDK-Python (mavsdk_grpc + bundled mavsdk_server); prints one JSON line.

Run as a subprocess by test_px4_orbit_follow_clients.py: ``python client_orbit_follow_grpc.py UDP GRPC SIM_SPEED``.
Same flow as client_orbit_follow_native.py (MAVSDK-Python's do_orbit and follow_me examples).
"""

from __future__ import annotations

import asyncio
import math
import sys
import time

from grpc_client import autopilot, disarmed, first, print_result
from mavsdk_grpc.action import OrbitYawBehavior
from mavsdk_grpc.follow_me import Config, FollowMeError, FollowMeResult, TargetLocation

from flycam_sitl.testing.waiting import PATIENCE

M_PER_DEG = 111_195.0


async def fly(udp: int, grpc_port: int, speed: float) -> dict[str, object]:
    out: dict[str, object] = {}
    async with autopilot(udp, grpc_port) as (drone, _):
        home = await first(drone.telemetry.home())
        lat0, lon0, alt0 = home.latitude_deg, home.longitude_deg, home.absolute_altitude_m
        await drone.follow_me.set_config(Config(8.0, 5.0, 0.1, Config.FollowAltitudeMode.CONSTANT, 5.0, 180.0))
        await drone.action.arm()
        await drone.action.takeoff()
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.position.down_m < -2.3:
                break
        await drone.action.do_orbit(6.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                    lat0 + 12.0 / M_PER_DEG, lon0, alt0 + 10.0)  # fmt: skip
        async for pv in drone.telemetry.position_velocity_ned():
            p = pv.position
            if abs(math.hypot(p.north_m - 12.0, p.east_m) - 6.0) < 0.7 and abs(p.down_m + 10.0) < 0.5:
                break
        radii, speeds = [], []
        async for pv in drone.telemetry.position_velocity_ned():
            radii.append(math.hypot(pv.position.north_m - 12.0, pv.position.east_m))
            speeds.append(math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s))
            if len(radii) >= 40:
                break
        out["orbit_radius"] = [min(radii), max(radii)]
        out["orbit_speed"] = sum(speeds) / len(speeds)
        out["orbit_mode"] = (await first(drone.telemetry.flight_mode())).name
        await drone.follow_me.start()
        # MAVSDK calls follow-me active once a HEARTBEAT shows the mode: PX4's next one, within a second
        deadline = time.monotonic() + PATIENCE * 5.0
        while not (active := await drone.follow_me.is_active()) and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        out["follow_active"] = active
        async def sim_s() -> float:  # the vehicle's clock (ATTITUDE_QUATERNION's time_boot_ms), whatever the load
            return float((await first(drone.telemetry.attitude_euler())).timestamp_us) * 1e-6

        t0, e = await sim_s(), 0.0
        deadline = time.monotonic() + PATIENCE * 6.0 / speed
        while e < 6.0 and time.monotonic() < deadline:  # a target walking east at 1 m/s of sim time, 10 m north
            e = await sim_s() - t0
            try:
                await drone.follow_me.set_target_location(TargetLocation(
                    lat0 + 10.0 / M_PER_DEG, lon0 + e / (M_PER_DEG * math.cos(math.radians(lat0))), alt0, 1e-3, 1.0,
                    0.0))  # fmt: skip
            except FollowMeError as exc:  # NOT_ACTIVE while mavsdk_server saw no HEARTBEAT for 3 s (a starved
                if exc._result.result is not FollowMeResult.Result.NOT_ACTIVE:  # SITL): it is again at the next one
                    raise
            await asyncio.sleep(0.1 / speed)
        pv = await first(drone.telemetry.position_velocity_ned())
        out["follow_target_east"] = e
        out["follow_position"] = [pv.position.north_m, pv.position.east_m, pv.position.down_m]
        out["follow_mode"] = (await first(drone.telemetry.flight_mode())).name
        await drone.follow_me.stop()
        await drone.action.land()
        await disarmed(drone)
        out["final_down"] = (await first(drone.telemetry.position_velocity_ned())).position.down_m
    return out


if __name__ == "__main__":
    print_result(fly(int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])), 180)
