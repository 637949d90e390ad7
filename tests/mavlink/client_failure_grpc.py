"""Failure injection through gRPC MAVSDK-Python's failure plugin (as examples/failure_injection.py); prints one JSON
line. Run as a subprocess by test_px4_manual_clients.py: ``python client_failure_grpc.py UDP_PORT GRPC_PORT``.
"""

from __future__ import annotations

import sys

from grpc_client import autopilot, print_result
from mavsdk_grpc import System
from mavsdk_grpc.failure import FailureError, FailureType, FailureUnit


async def inject(drone: System, unit: FailureUnit, ftype: FailureType, instance: int = 0) -> str:
    try:
        await drone.failure.inject(unit, ftype, instance)
    except FailureError as exc:
        return str(exc._result.result.name)
    return "SUCCESS"


async def fly(udp: int, grpc_port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    async with autopilot(udp, grpc_port, home=False) as (drone, _):
        await drone.param.set_param_int("SYS_FAILURE_EN", 1)
        out["no_motor_9"] = await inject(drone, FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 9)
        await drone.action.arm()
        await drone.action.takeoff()
        async for pv in drone.telemetry.position_velocity_ned():
            if pv.position.down_m < -2.0:
                break
        texts = drone.telemetry.status_text()
        out["motor_off"] = await inject(drone, FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
        async for text in texts:  # it falls and crashes
            if text.text.startswith("Crash"):
                out["crash"] = text.text
                break
        async for armed in drone.telemetry.armed():
            out["armed"] = armed
            break
    return out


if __name__ == "__main__":
    print_result(fly(int(sys.argv[1]), int(sys.argv[2])), 90)
