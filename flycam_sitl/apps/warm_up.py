"""Compile every numba kernel of the SITL once, before processes race to (`python3 -m flycam_sitl.apps.warm_up`).

Numba compiles a kernel on its first call and keeps it in its on-disk cache (``cache=True``); a process that finds
no cache entry compiles it itself, and several processes starting together (a test suite's workers, ``fly``'s SITL
and agents at once) all do, at 3-25 s per kernel on a loaded 2-core machine. ``core.sim.warm_up`` compiles the
physics; this flies a two-vehicle fleet (one PX4, one ArduCopter personality) for WARM_SIM_S of simulation time at
WARM_SPEED, with a client on vehicle 0's API link that answers with a HEARTBEAT and offboard setpoints, so
that the frame loop's kernels (telemetry, isolation, the batched UDP send and receive) are compiled with the types
they are called with, and the benchmarks' frame scanner is called once. Everything binds 127.0.0.1 on free ports.
"""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flycam_sitl.adapters.mavlink import batch_udp  # noqa: E402
from flycam_sitl.adapters.ports import free_address_plan  # noqa: E402
from flycam_sitl.apps.sitl import Fleet, FleetConfig  # noqa: E402
from flycam_sitl.core.sim import warm_up as warm_up_core  # noqa: E402

WARM_SIM_S = 2.0  # s of simulation time flown (at least)
WARM_SPEED = 4.0  # sim s per wall s once compiled: the client's answers keep up (as fast as it goes would not)
WALL_LIMIT_S = 600.0  # wall s after which the warm-up gives up (a machine so slow that compiling takes that long)


def warm_up() -> float:
    """Compile (or load) every kernel; the simulation time flown (s)."""
    warm_up_core()
    plan = free_address_plan(2)
    config = FleetConfig(vehicles=2, autopilot=("px4", "ardupilot"), speed=WARM_SPEED, base_port=plan.base_port,
                         gcs_port=plan.gcs_port, api_local_base=plan.api_local_base,
                         gcs_local_base=plan.gcs_local_base, flight_log_min=0.0)  # fmt: skip
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                           mavlink.MAV_STATE_ACTIVE, 3).pack(mav)  # fmt: skip
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client, Fleet(config) as fleet:
        client.bind(("127.0.0.1", plan.base_port))  # vehicle 0's API link sends here (udpin, as a client listens)
        client.settimeout(0.05)
        end = time.monotonic() + WALL_LIMIT_S
        seen = [np.zeros(1, dtype=np.int64) for _ in range(4)]  # the scanner's per-vehicle outputs (vehicle 0)
        while fleet.t < WARM_SIM_S and time.monotonic() < end:
            try:
                data, addr = client.recvfrom(65535)
            except TimeoutError:
                continue
            sp = mavlink.MAVLink_set_position_target_local_ned_message(
                int(fleet.t * 1000) & 0xFFFFFFFF, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b0000_1100_0000_0111,
                0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0, 0).pack(mav)  # fmt: skip
            client.sendto(hb + sp, addr)
            buf = np.frombuffer(data, dtype=np.uint8).copy()
            batch_udp.frames_in(buf, len(data))
            batch_udp.scan_frames(buf, len(data), 0, *seen)
        t = float(fleet.t)
    return t


def main() -> int:
    t0 = time.monotonic()
    flown = warm_up()
    print(f"warm-up: every kernel compiled or loaded ({flown:.1f} s simulated, {time.monotonic() - t0:.1f} s wall)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
