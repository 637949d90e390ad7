"""Fly one vehicle with sticks through gRPC MAVSDK-Python's manual_control plugin; prints one JSON line.

Run as a subprocess by test_px4_manual_clients.py: ``python client_manual_grpc.py UDP_PORT GRPC_PORT``.
"""

from __future__ import annotations

import asyncio
import sys

from grpc_client import autopilot, mode_containing, print_result
from mavsdk_grpc import System


async def fly(udp: int, grpc_port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    sticks = [0.0, 0.0, 0.5, 0.0]

    async def send(drone: System) -> None:
        while True:
            await drone.manual_control.set_manual_control_input(*sticks)
            await asyncio.sleep(0.05)

    async with autopilot(udp, grpc_port, home=False) as (drone, _):
        await drone.manual_control.set_manual_control_input(*sticks)
        sender = asyncio.ensure_future(send(drone))
        await drone.action.arm()
        await drone.action.takeoff()
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.position.down_m < -2.0:
                break
        await drone.manual_control.start_position_control()
        out["posctl"] = await mode_containing(drone, "POSCTL")
        sticks[1] = 1.0  # y: roll right -> east
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.velocity.east_m_s > 6.0:
                out["east"] = pv.velocity.east_m_s
                break
        sticks[1] = 0.0
        sticks[2] = 0.0  # throttle down: descend at MPC_Z_VEL_MAX_DN
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.velocity.down_m_s > 1.2:
                out["down"] = pv.velocity.down_m_s
                break
        sender.cancel()
    return out


if __name__ == "__main__":
    print_result(fly(int(sys.argv[1]), int(sys.argv[2])), 90)
