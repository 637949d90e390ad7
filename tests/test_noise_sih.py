"""``--noise sih`` against the real PX4 SIH, over real UDP: a hover of 40 s, what a pymavlink client reads in
LOCAL_POSITION_NED against the truth of the same frame. Real PX4 SIH + EKF2 (tests/data/reference/px4, two runs):
estimate against truth RMS 0.12-0.19 m horizontally, 0.34-0.50 m vertically."""

from __future__ import annotations

import math
import random
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.config.world import NoisePreset, WorldSpec
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.apps.sitl import Fleet, FleetConfig

N = 12  # vehicles: with a correlation time of 8 s, one vehicle's 40 s says little; twelve give the RMS to ~10 %
NAN = math.nan
pytestmark = pytest.mark.slow


def test_sih_estimate_error_over_a_hover_is_the_real_sih_one() -> None:
    rng = random.Random()
    base, api_local = free_udp_block(N, rng), free_udp_block(N, rng)
    fleet = Fleet(FleetConfig(vehicles=N, base_port=base, api_local_base=api_local, gcs_port=0, seed=11,
                              world=WorldSpec(noise=NoisePreset.SIH)))  # fmt: skip
    socks = []
    try:
        for i in range(N):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            s.bind(("127.0.0.1", base + i))
            s.setblocking(False)
            socks.append(s)
        mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        truth: dict[int, np.ndarray] = {}  # time_boot_ms -> (N, 3) true position of that frame
        got: list[tuple[int, int, float, float, float]] = []  # (vehicle, time_boot_ms, x, y, z) as received

        def send(i: int, cmd: int, *p: float) -> None:
            msg = mavlink.MAVLink_command_long_message(i + 1, 1, cmd, 0, *p)
            socks[i].sendto(msg.pack(mav), ("127.0.0.1", api_local + i))
            mav.seq = (mav.seq + 1) & 0xFF

        hover_from = 1500  # frames (15 s): armed at 1.2 s, took off at 2 s, at MIS_TAKEOFF_ALT (2.5 m) well before
        for k in range(hover_from + 4000):  # then 40 s of hover
            if 120 <= k <= 180 and k % 20 == 0:
                for i in range(N):
                    send(i, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0)
            if 200 <= k <= 260 and k % 20 == 0:
                for i in range(N):
                    send(i, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, NAN)
            fleet._poll(0.0)
            fleet.step_frame()
            if k >= hover_from:
                truth[int(round(fleet.t * 1000))] = fleet.arrays.state.x.copy()
            for i, s in enumerate(socks):
                while True:
                    try:
                        data = s.recv(65535)
                    except BlockingIOError:
                        break
                    for m in parser.parse_buffer(data) or []:
                        if m.get_type() == "LOCAL_POSITION_NED" and int(m.time_boot_ms) in truth:
                            got.append((i, int(m.time_boot_ms), m.x, m.y, m.z))
    finally:
        fleet.close()
        for s in socks:
            s.close()
    assert len(got) > N * 40 * 20  # LOCAL_POSITION_NED of the API link (default 30 Hz; 25 Hz seen)
    err = np.array([np.array([x, y, z]) - truth[t][i] for i, t, x, y, z in got])
    heights = -np.array([truth[t][i][2] for i, t, *_ in got])
    assert heights.min() > 2.0  # every vehicle was hovering
    horizontal = float(np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2)))
    vertical = float(np.sqrt(np.mean(err[:, 2] ** 2)))
    print(f"sih over a 40 s hover of {N} vehicles: RMS horizontal {horizontal:.3f} m, vertical {vertical:.3f} m")
    assert 0.12 <= horizontal <= 0.19, horizontal
    assert 0.34 <= vertical <= 0.50, vertical
