"""The agent asks its vehicle only for what it reads, at the law's rate, and the SITL sends those streams together:
one datagram per law tick carrying the position, the attitude and the microsecond stamp of the same instant."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client import fast_rx
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.telemetry import STREAM_INDEX, StreamTable
from flycam_sitl.apps.agent.connect import TICK_STREAMS, request_streams, stream_rates, wait_team_clock
from flycam_sitl.apps.sitl import FleetConfig, FleetProcess
from flycam_sitl.testing.ports import fleet_ports

SPEED = 4.0


def test_streams_set_to_one_rate_come_due_in_the_same_frames() -> None:
    frame = 0.01
    table = StreamTable(4, frame)
    ids = [STREAM_INDEX[m] for m in TICK_STREAMS]
    for k, mid in enumerate(TICK_STREAMS):  # asked one after another, in different frames, any order
        table.set_interval(2, 0, mid, 40_000, 0.013 + 0.031 * k)
    frames: dict[int, set[int]] = {}
    for k in range(1, 400):
        b, li, s = table.due(k * frame)
        for bi, lk, si in zip(b, li, s, strict=True):
            if bi == 2 and lk == 0 and si in ids:
                frames.setdefault(k, set()).add(si)
    steady = [v for k, v in frames.items() if k > 15]
    assert len(steady) in (96, 97) and all(v == set(ids) for v in steady)  # 25 Hz, the three together
    assert set(np.diff(sorted(k for k in frames if k > 15))) == {4}


def test_stream_rates_are_what_the_agent_reads() -> None:
    rates = dict(stream_rates(25.0))
    assert {m: rates[m] for m in TICK_STREAMS} == dict.fromkeys(TICK_STREAMS, 25.0)
    assert rates[mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE] == 5.0
    assert rates[mavlink.MAVLINK_MSG_ID_SYSTEM_TIME] == 1.0  # the team clock's samples (UTC and boot time)
    off = {m for m, hz in rates.items() if hz == 0.0}
    assert off == {mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                   mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
                   mavlink.MAVLINK_MSG_ID_BATTERY_STATUS}  # fmt: skip
    assert mavlink.MAVLINK_MSG_ID_HEARTBEAT not in rates and mavlink.MAVLINK_MSG_ID_HOME_POSITION not in rates


@pytest.mark.timeout(600)
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_vehicle_sends_the_agent_one_datagram_per_tick(autopilot: str) -> None:
    ports = fleet_ports(1)  # every port of the fleet searched free (the vehicle's own sockets too, not 14580/18570)
    cfg = FleetConfig(vehicles=1, speed=SPEED, autopilot=(autopilot,), **ports.as_dict())
    with FleetProcess(cfg, ready_timeout=240), VehicleLink(f"udpin:127.0.0.1:{ports.base_port}", 1) as link:
        link.wait_vehicle(30.0, need_position=False)
        request_streams(link, 0, 25.0)
        link.wait_vehicle(30.0)
        assert wait_team_clock(link, 0, 30.0)  # stamps on UTC from here on (no jump inside the measurement)
        kinds: Counter[str] = Counter()
        datagrams = 0
        recv = link.conn.recv

        def counting_recv(n: int | None = None) -> bytes:
            nonlocal datagrams
            data: bytes = recv() if n is None else recv(n)
            datagrams += bool(data)
            return data

        link.conn.recv = counting_recv
        handle = link._handle
        refined = 0

        def counting_handle(msg: mavlink.MAVLink_message) -> None:
            nonlocal refined
            kinds[msg.get_type()] += 1
            handle(msg)
            if msg.get_type() == "HIGHRES_IMU":  # the position got the us stamp of its instant
                refined += link.tm.t_boot == msg.time_usec * 1e-6

        link._handle = counting_handle  # type: ignore[method-assign]
        handle_hot = link._handle_hot

        def counting_hot(f: fast_rx.Flat) -> None:  # the hot frames fast_rx decoded (no message objects)
            nonlocal refined
            mid, _src, _comp, vals = f
            name = str(mavlink.mavlink_map[mid].msgname)
            kinds[name] += 1
            handle_hot(f)
            if name == "HIGHRES_IMU":
                refined += link.tm.t_boot == vals[fast_rx.INDEX[mid]["time_usec"]] * 1e-6

        link._handle_hot = counting_hot  # type: ignore[method-assign]
        t_asked = link.tm.t
        while link.tm.t - t_asked < 0.5:  # 0.5 s of vehicle time: the rates of before the requests are gone
            link.poll(0.05)
        kinds.clear()
        datagrams, t0, refined = 0, link.tm.t, 0
        while link.tm.t - t0 < 4.0:  # 4 s of vehicle time
            link.poll(0.1)
        sim = link.tm.t - t0
    for name in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "HIGHRES_IMU"):
        assert kinds[name] / sim == pytest.approx(25.0, rel=0.1), (name, kinds)
    assert kinds["EXTENDED_SYS_STATE"] / sim == pytest.approx(5.0, rel=0.3), kinds
    assert not {"ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "GPS_RAW_INT", "BATTERY_STATUS"} & set(kinds)
    assert refined >= 0.9 * kinds["LOCAL_POSITION_NED"]
    assert kinds["SYSTEM_TIME"] / sim == pytest.approx(1.0, abs=0.5), kinds
    # the three at 25 Hz share a datagram: about one per tick (+ landed state, heartbeat, home, system time where
    # not aligned)
    assert datagrams / sim < 25.0 + 5.0 + 1.0 + 1.0 + 1.0, (datagrams, sim, kinds)
