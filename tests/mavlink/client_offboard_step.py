"""MAVSDK's offboard flow with a 50 m position step (as MAVSDK-Python's offboard_position_ned example flies it), in
either flavour; prints one JSON line. Run by test_envelope_clients.py:

    python client_offboard_step.py native UDP_PORT
    python client_offboard_step.py grpc UDP_PORT GRPC_PORT
"""

from __future__ import annotations

import asyncio
import json
import sys
import time

STEP_N, ALT = 50.0, 10.0


def native(udp: int) -> dict[str, object]:
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw
    from mavsdk.plugins.telemetry import Telemetry
    from native_client import first_autopilot

    m, s = first_autopilot(udp, 10.0)
    tel, act, off = Telemetry(s), Action(s), Offboard(s)
    deadline = time.monotonic() + 20
    while not tel.health().is_armable and time.monotonic() < deadline:
        time.sleep(0.1)
    act.set_takeoff_altitude(ALT)
    act.arm()
    act.takeoff()
    while tel.position_velocity_ned().position.down_m > -(ALT - 0.3):
        time.sleep(0.1)
    off.set_position_ned(PositionNedYaw(0.0, 0.0, -ALT, 0.0))
    off.start()
    off.set_position_ned(PositionNedYaw(STEP_N, 0.0, -ALT, 0.0))
    t0 = time.monotonic()
    while abs(tel.position_velocity_ned().position.north_m - STEP_N) > 0.5 and time.monotonic() - t0 < 60:
        time.sleep(0.1)
    return {"north": tel.position_velocity_ned().position.north_m, "mode": tel.flight_mode().name}


async def grpc(udp: int, grpc_port: int) -> dict[str, object]:
    from grpc_client import autopilot, first
    from mavsdk_grpc.offboard import PositionNedYaw

    async with autopilot(udp, grpc_port, home=False) as (drone, _):
        await drone.action.set_takeoff_altitude(ALT)
        await drone.action.arm()
        await drone.action.takeoff()
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.position.down_m < -(ALT - 0.3):
                break
        await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -ALT, 0.0))
        await drone.offboard.start()
        await drone.offboard.set_position_ned(PositionNedYaw(STEP_N, 0.0, -ALT, 0.0))
        t0 = time.monotonic()
        north = 0.0
        async for pv in drone.telemetry.position_velocity_ned():
            north = pv.position.north_m
            if abs(north - STEP_N) <= 0.5 or time.monotonic() - t0 > 60:
                break
        return {"north": north, "mode": (await first(drone.telemetry.flight_mode())).name}


def main() -> None:
    flavour, udp = sys.argv[1], int(sys.argv[2])
    out = native(udp) if flavour == "native" else asyncio.run(grpc(udp, int(sys.argv[3])))
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
