"""MAVSDK's manual_control and failure plugins against the fleet (native and gRPC MAVSDK, unmodified libraries):
the vehicle enters POSCTL / ALTCTL and moves with the sticks; GPS off lands it, a motor off crashes it."""

from __future__ import annotations

import pytest
from clients import free_tcp_port, run_client, vehicles

pytestmark = pytest.mark.slow

#: COM_RC_LOSS_T for the stick-flying tests (PX4: 0.5 s): they fly the sticks, not their loss, and a client starved
#: for half a second on a loaded machine would otherwise lose RC and hand the vehicle to the failsafe
RC_LOSS_T = 3.0


def test_native_mavsdk_manual_control_moves_the_vehicle():
    with vehicles(speed=2.0) as (fleet, port):
        assert fleet.vehicles[0].params.set("COM_RC_LOSS_T", RC_LOSS_T) is None
        r = run_client("client_manual_native.py", port)
        assert r["posctl"] == "POSCTL" and r["altctl"] == "ALTCTL"
        assert 6.0 < r["north"] < 10.6 and abs(r["alt_change"]) < 1.0  # x stick forward, altitude held
        assert fleet.vehicles[0].personality.rc_available()


def test_grpc_mavsdk_manual_control_moves_the_vehicle():
    with vehicles(speed=2.0) as (fleet, port):
        assert fleet.vehicles[0].params.set("COM_RC_LOSS_T", RC_LOSS_T) is None
        r = run_client("client_manual_grpc.py", port, free_tcp_port())
        assert r["posctl"] == "POSCTL"
        assert 6.0 < r["east"] < 10.6 and 1.2 < r["down"] < 1.7  # y stick right; throttle 0: MPC_Z_VEL_MAX_DN
        assert fleet.vehicles[0].armed


def test_native_mavsdk_failure_injection_gps():
    with vehicles(speed=2.0) as (fleet, port):
        r = run_client("client_failure_native.py", port)
        assert r["battery"] == "SUCCESS"  # the battery's monitoring disconnects (apps/sitl/battery.py)
        assert r["gps_off"] == "SUCCESS" and r["fix"] == "NO_FIX" and r["mode"] == "LAND" and r["gps_ok"] == "SUCCESS"
        assert fleet.vehicles[0].params["SYS_FAILURE_EN"] == 1


def test_grpc_mavsdk_failure_injection_motor():
    with vehicles(speed=2.0) as (fleet, port):
        r = run_client("client_failure_grpc.py", port, free_tcp_port())
        assert r["no_motor_9"] == "DENIED" and r["motor_off"] == "SUCCESS"
        assert r["crash"].startswith("Crash:") and r["armed"] is False and fleet.vehicles[0].crashed
