"""MAVSDK's geofence flow with both MAVSDK flavours and its log_files flow (native: no log, the flight log, the tlog)
against the SITL (subprocess clients)."""

from __future__ import annotations

import pytest
from clients import free_tcp_port, run_client, vehicles
from pymavlink import mavutil

from flycam_sitl.adapters.mavlink.fence import FENCE

pytestmark = pytest.mark.slow


def test_native_mavsdk_geofence_upload_download_clear():
    with vehicles(speed=2.0) as (fleet, port):
        r = run_client("client_px4_geofence_native.py", port)
        assert r["downloaded"] == [1, 1, 4] and abs(r["circle_radius"] - 5.0) < 1e-6
        assert r["bad_upload"] != "accepted" and r["after_bad"] == 1  # a 2-vertex polygon: MISSION_ACK error
        assert r["after_clear"] == [0, 0]
        assert fleet.vehicles[0].mission.count(FENCE) == 0 and fleet.vehicles[0].personality.geofence.areas.empty


def test_grpc_mavsdk_geofence_flow_holds_at_the_fence():
    with vehicles(speed=2.0) as (fleet, port):
        r = run_client("client_px4_geofence_grpc.py", port, free_tcp_port(), timeout=180)
        assert r["downloaded"] == [1, 1, 4]
        assert "Geofence violation" in r["texts"] and "Failsafe activated: geofence breach, hold" in r["texts"]
        # the polygon ends 7.4 m east of home; Hold brakes from 5 m/s in about 6 m (PX4: v^2/2a + va/2j), short of 20 m
        assert "HOLD" in r["mode"] and 7.0 < r["stopped_east"] < 16.0
        assert r["after_clear"] == [0, 0]
        assert fleet.vehicles[0].mission.count(FENCE) == 0


def test_native_mavsdk_log_download_with_and_without_tlog(tmp_path):
    with vehicles(speed=2.0, flight_log_min=0.0) as (_, port):
        r = run_client("client_px4_logs_native.py", port, tmp_path)
        assert "NO_LOGFILES" in r["error"]  # LOG_ENTRY num_logs 0 answered (no answer would be TIMEOUT)
    flight = tmp_path / "flight"  # MAVSDK does not overwrite a file: each download into its own directory
    flight.mkdir()
    with vehicles(speed=2.0) as (_, port):  # the flight log, there by default as on PX4
        r = run_client("client_px4_logs_native.py", port, flight)
        ((log_id, size),) = r["entries"]
        assert log_id == 0 and size > 0 and r["results"] == ["SUCCESS"]
        tlog = flight / "log-0.tlog"  # mavutil reads a file by its extension (.bin would be a dataflash log)
        tlog.write_bytes((flight / "log-0.bin").read_bytes())
        log = mavutil.mavlink_connection(str(tlog))
        kinds = set()
        while (m := log.recv_match()) is not None:
            kinds.add(m.get_type())
        assert {"HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE"} <= kinds
        assert "BAD_DATA" not in kinds
    with vehicles(speed=2.0, tlog_dir=tmp_path / "tlogs") as (_, port):
        r = run_client("client_px4_logs_native.py", port, tmp_path)
        ((log_id, size),) = r["entries"]
        assert log_id == 0 and size > 1000 and r["results"] == ["SUCCESS"]
        got = (tmp_path / "log-0.bin").read_bytes()
        assert got == (tmp_path / "tlogs" / "vehicle_001.tlog").read_bytes()[:size] and len(got) == size
