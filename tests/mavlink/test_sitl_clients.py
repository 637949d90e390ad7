"""Unmodified real clients against the fleet: native MAVSDK, gRPC MAVSDK (mavsdk_server), MAVProxy."""

from __future__ import annotations

import numpy as np
import pytest
from clients import free_tcp_port, mavproxy_param_fetch, run_client, vehicles

from flycam_sitl.apps.sitl import Fleet
from flycam_sitl.apps.sitl.process import wait_until

pytestmark = pytest.mark.slow


def _check_flight(r: dict, fleet: Fleet) -> None:  # type: ignore[type-arg]
    assert all(r["health"])
    volts, pct, amps = r["battery"]  # telemetry.battery() from BATTERY_STATUS (core/battery.py, 4S 5000 mAh)
    assert 15.0 < volts < 16.2 and 98.0 <= pct <= 100.0 and 8.0 < amps < 20.0
    assert "OFFBOARD" in r["offboard_mode"] and "HOLD" in r["after_stop"]
    assert abs(r["velocity_east"] - 1.0) < 0.05
    assert abs(r["final_down"]) < 0.05 and "ON_GROUND" in r["landed_state"]
    t, state = fleet.snapshot()
    assert np.isfinite(state.data).all() and not fleet.vehicles[0].armed and state.landed[0]


def test_native_mavsdk_flies_a_vehicle():
    with vehicles(speed=2.0) as (fleet, port):
        r = run_client("client_native_mavsdk.py", port)
        assert r["sysid"] == 1 and abs(r["takeoff_altitude"] - 3.0) < 1e-6
        assert fleet.vehicles[0].params["MIS_TAKEOFF_ALT"] == 3.0  # set through PARAM_SET by MAVSDK
        _check_flight(r, fleet)


def test_grpc_mavsdk_flies_a_vehicle():
    with vehicles(speed=2.0) as (fleet, port):
        r = run_client("client_grpc_mavsdk.py", port, free_tcp_port())
        assert r["uid"]  # AUTOPILOT_VERSION received
        _check_flight(r, fleet)


def test_mavproxy_loads_all_parameters(tmp_path):
    for attempt in range(3):  # the port was searched free, then MAVProxy binds it: another job may take it between
        with vehicles(2, speed=1.0) as (fleet, port):
            n = len(fleet.vehicles[0].params.specs)
            text = mavproxy_param_fetch(port, tmp_path)
            if "Address already in use" in text and attempt < 2:
                continue  # the suite's rule for racing port searches: a new search, not a failure
            assert f"Received {n} parameters" in text, text[-3000:]
            assert wait_until(lambda: (tmp_path / "mav.parm").exists(), 5)
            saved = (tmp_path / "mav.parm").read_text()
            names = {line.split()[0] for line in saved.splitlines() if line.strip() and not line.startswith("#")}
            assert len(names) == n and {"MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "MAV_SYS_ID"} <= names
            break


def test_native_mavsdk_sees_every_vehicle_on_the_gcs_port_and_flies_one():
    with vehicles(3, speed=2.0) as (fleet, _):
        r = run_client("client_native_multi.py", fleet.config.gcs_port, 3, 2)
        assert r["ids"] == [1, 2, 3] and r["uids"] == 3 and r["alt"] > 2.0
        assert [v.armed for v in fleet.vehicles] == [False, True, False]
        t, state = fleet.snapshot()
        assert state.landed[0] and state.landed[2] and not state.landed[1]
