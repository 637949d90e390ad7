"""MAVSDK's own mission and mission_raw flows, unmodified, with both MAVSDK flavours (subprocess clients). The fleet
runs at x6: the clients only wait on telemetry and mission progress (their one pause is a Hold of any length), and
nothing here asserts a client's timing."""

from __future__ import annotations

import pytest
from clients import free_tcp_port, run_client, vehicles

from flycam_sitl.apps.sitl import Fleet

pytestmark = pytest.mark.slow


def _check(r: dict, fleet: Fleet, n_items: int) -> None:  # type: ignore[type-arg]
    assert r["downloaded"] == n_items and "HOLD" in r["paused_mode"]  # pause = Hold
    assert r["progress"] == [n_items, n_items]  # MAVSDK's mission item count (its RTL item not included)
    assert r["final_home_distance"] < 1.0  # RTL after the mission landed at home
    assert r["raw_downloaded"] == [22, 16, 21]
    north, east, down = r["raw_final"]
    assert abs(north) < 1.0 and abs(down) < 0.05  # landed by the NAV_LAND item, east of home
    v = fleet.vehicles[0]
    assert not v.armed and not v.crashed and v.mission.count() == 3


def test_native_mavsdk_mission_and_mission_raw():
    with vehicles(speed=6.0) as (fleet, port):
        r = run_client("client_px4_mission_native.py", port, timeout=240)
        assert r["after_clear"] == 0
        _check(r, fleet, 3)
        assert abs(r["raw_final"][1] - 8.0) < 1.0


def test_grpc_mavsdk_mission_and_mission_raw():
    with vehicles(speed=6.0) as (fleet, port):
        r = run_client("client_px4_mission_grpc.py", port, free_tcp_port(), timeout=240)
        assert r["finished"] is True
        _check(r, fleet, 2)
        assert abs(r["raw_final"][1] - 6.0) < 1.0
