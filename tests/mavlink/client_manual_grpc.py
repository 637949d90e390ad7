"""Fly one vehicle with sticks through gRPC MAVSDK-Python's manual_control plugin; prints one JSON line.

Run as a subprocess by test_px4_manual_clients.py: ``python client_manual_grpc.py UDP_PORT GRPC_PORT``.
"""

from __future__ import annotations

import asyncio
import json
import sys

from mavsdk_grpc import System


async def fly(udp: int, grpc_port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://0.0.0.0:{udp}")
    sticks = [0.0, 0.0, 0.5, 0.0]

    async def send() -> None:
        while True:
            await drone.manual_control.set_manual_control_input(*sticks)
            await asyncio.sleep(0.05)

    try:
        async for st in drone.core.connection_state():
            if st.is_connected:
                break
        async for h in drone.telemetry.health():
            if h.is_global_position_ok and h.is_armable:
                break
        await drone.manual_control.set_manual_control_input(*sticks)
        sender = asyncio.ensure_future(send())
        await drone.action.arm()
        await drone.action.takeoff()
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.position.down_m < -2.0:
                break
        await drone.manual_control.start_position_control()
        async for fm in drone.telemetry.flight_mode():
            if "POSCTL" in fm.name:
                out["posctl"] = fm.name
                break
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
    finally:
        drone._stop_mavsdk_server()
    return out


if __name__ == "__main__":
    result = asyncio.run(asyncio.wait_for(fly(int(sys.argv[1]), int(sys.argv[2])), 90))
    print(json.dumps(result), flush=True)
