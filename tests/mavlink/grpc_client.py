"""What the gRPC MAVSDK-Python client scripts (client_*grpc*.py, run as subprocesses from this directory) share: the
connection to mavsdk_server (started by mavsdk_grpc, stopped here), the waits for a connected, healthy vehicle, and
the one JSON line each script prints. The native-MAVSDK scripts' counterpart is native_client.py."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator, Awaitable
from contextlib import asynccontextmanager
from typing import Any

from mavsdk_grpc import System

from flycam_sitl.testing.waiting import PATIENCE


async def first(gen):  # type: ignore[no-untyped-def]
    """The first item of a telemetry stream."""
    async for x in gen:
        return x


async def mode_containing(drone: System, part: str) -> str:
    """Wait for a flight mode whose name contains ``part`` (e.g. "HOLD"); its name."""
    async for fm in drone.telemetry.flight_mode():
        if part in fm.name:
            return str(fm.name)
    raise RuntimeError("flight_mode stream ended")


async def disarmed(drone: System) -> None:
    """Wait until the vehicle is disarmed (landed, or crashed)."""
    async for armed in drone.telemetry.armed():
        if not armed:
            return


@asynccontextmanager
async def autopilot(udp: int, grpc_port: int, home: bool = True) -> AsyncIterator[tuple[System, Any]]:
    """A System on mavsdk_server ``grpc_port`` listening on udpin UDP, once connected and armable with a global
    position (and a home position when ``home``): (drone, that telemetry.health()). mavsdk_server is stopped after."""
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://0.0.0.0:{udp}")
    try:
        async for st in drone.core.connection_state():
            if st.is_connected:
                break
        async for h in drone.telemetry.health():
            if h.is_global_position_ok and h.is_armable and (h.is_home_position_ok or not home):
                break
        yield drone, h
    finally:
        drone._stop_mavsdk_server()


def print_result(flight: Awaitable[dict[str, object]], timeout: float) -> None:
    """Run the script's flight with a deadline (``timeout`` stretched by the suite's PATIENCE) and print its
    observations as the one JSON line the test reads."""
    out = asyncio.run(asyncio.wait_for(flight, PATIENCE * timeout))  # type: ignore[arg-type]
    print(json.dumps(out), flush=True)
