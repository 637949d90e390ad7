"""Fly one vehicle with the gRPC MAVSDK-Python (mavsdk_grpc + bundled mavsdk_server); prints one JSON line.

Run as a subprocess by test_sitl_clients.py: ``python client_grpc_mavsdk.py UDP_PORT GRPC_PORT``.
"""

from __future__ import annotations

import math
import sys

from grpc_client import autopilot, disarmed, first, mode_containing, print_result
from mavsdk_grpc.offboard import PositionNedYaw, VelocityNedYaw


async def fly(udp: int, grpc_port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    async with autopilot(udp, grpc_port) as (drone, h):
        out["health"] = [h.is_gyrometer_calibration_ok, h.is_accelerometer_calibration_ok,
                         h.is_magnetometer_calibration_ok, h.is_local_position_ok]
        out["uid"] = (await drone.info.get_identification()).hardware_uid
        await drone.action.arm()
        await drone.action.takeoff()
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.position.down_m < -2.3:
                break
        async for b in drone.telemetry.battery():
            if b.current_battery_a > 1.0:  # BATTERY_STATUS in the air
                out["battery"] = [b.voltage_v, b.remaining_percent, b.current_battery_a]
                break
        await drone.offboard.set_position_ned(PositionNedYaw(3.0, 2.0, -4.0, 90.0))
        await drone.offboard.start()
        async for pv in drone.telemetry.position_velocity_ned():
            p = pv.position
            if math.dist((p.north_m, p.east_m, p.down_m), (3.0, 2.0, -4.0)) < 0.15:
                break
        async for att in drone.telemetry.attitude_euler():
            if abs(att.yaw_deg - 90.0) < 3.0:
                break
        out["offboard_mode"] = await mode_containing(drone, "OFFBOARD")
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 90.0))
        async for pv in drone.telemetry.position_velocity_ned():
            if abs(pv.velocity.east_m_s - 1.0) < 0.05:
                out["velocity_east"] = pv.velocity.east_m_s
                break
        await drone.offboard.stop()
        out["after_stop"] = await mode_containing(drone, "HOLD")
        await drone.action.land()
        await disarmed(drone)
        pv = await first(drone.telemetry.position_velocity_ned())
        out["final_down"] = pv.position.down_m
        out["landed_state"] = (await first(drone.telemetry.landed_state())).name
    return out


if __name__ == "__main__":
    print_result(fly(int(sys.argv[1]), int(sys.argv[2])), 90)
