"""Orbit (DO_ORBIT) and follow-me (FOLLOW_TARGET) with both MAVSDK flavours (subprocess clients): the flows of
MAVSDK-Python's do_orbit and follow_me examples."""

from __future__ import annotations

import pytest
from clients import free_tcp_port, run_client, vehicles

from flycam_sitl.apps.sitl import Fleet

pytestmark = pytest.mark.slow
SPEED = 2.0


def _check(r: dict, fleet: Fleet) -> None:  # type: ignore[type-arg]
    lo, hi = r["orbit_radius"]
    # a 6 m circle at 2 m/s, flown as PX4 flies it: slower than asked (real PX4: 2.3 m/s for 3 m/s at 10 m)
    assert 5.0 < lo and hi < 7.0 and 1.2 < r["orbit_speed"] < 2.1
    assert r["follow_active"] is True and r["follow_mode"] == "FOLLOW_ME"
    north, east, down = r["follow_position"]
    assert abs(north - 10.0) < 1.5 and abs(down + 8.0) < 0.7  # on the target's line, FLW_TGT_HT (set_config: 8 m)
    assert 3.5 < r["follow_target_east"] - east < 6.5  # behind the target walking east (FLW_TGT_DST 5 m)
    assert abs(r["final_down"]) < 0.05
    v = fleet.vehicles[0]
    assert v.params["FLW_TGT_DST"] == 5.0 and not v.armed and not v.crashed


def test_native_mavsdk_orbit_and_follow_me():
    with vehicles(speed=SPEED) as (fleet, port):
        r = run_client("client_orbit_follow_native.py", port, SPEED, timeout=180)
        _check(r, fleet)


def test_grpc_mavsdk_orbit_and_follow_me():
    with vehicles(speed=SPEED) as (fleet, port):
        r = run_client("client_orbit_follow_grpc.py", port, free_tcp_port(), SPEED, timeout=200)
        _check(r, fleet)
