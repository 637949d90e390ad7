"""Unmodified real clients against the fleet: native MAVSDK, gRPC MAVSDK (mavsdk_server), MAVProxy."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from sitl_gcs import fleet_ports

from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.process import wait_until

HERE = Path(__file__).resolve().parent
pytestmark = pytest.mark.slow


def _free_tcp() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return int(port)


def _run_client(args: list[str], timeout: float = 120) -> dict:  # type: ignore[type-arg]
    out = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, cwd=HERE)
    lines = [x for x in out.stdout.splitlines() if x.startswith("{")]
    assert out.returncode == 0 and lines, f"client failed ({out.returncode}): {out.stdout[-2000:]} {out.stderr[-2000:]}"
    return json.loads(lines[-1])  # type: ignore[no-any-return]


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
    ports = fleet_ports(1)
    with Fleet(FleetConfig(vehicles=1, speed=2.0, **ports)) as fleet:
        r = _run_client(["client_native_mavsdk.py", str(ports["base_port"])])
        assert r["sysid"] == 1 and abs(r["takeoff_altitude"] - 3.0) < 1e-6
        assert fleet.vehicles[0].params["MIS_TAKEOFF_ALT"] == 3.0  # set through PARAM_SET by MAVSDK
        _check_flight(r, fleet)


def test_grpc_mavsdk_flies_a_vehicle():
    ports = fleet_ports(1)
    with Fleet(FleetConfig(vehicles=1, speed=2.0, **ports)) as fleet:
        r = _run_client(["client_grpc_mavsdk.py", str(ports["base_port"]), str(_free_tcp())])
        assert r["uid"]  # AUTOPILOT_VERSION received
        _check_flight(r, fleet)


def test_mavproxy_loads_all_parameters(tmp_path):
    ports = fleet_ports(2)
    with Fleet(FleetConfig(vehicles=2, **ports)) as fleet:
        cmd = ["mavproxy.py", f"--master=udpin:127.0.0.1:{ports['base_port']}", "--non-interactive",
               f"--state-basedir={tmp_path}", "--cmd=param fetch"]  # fmt: skip
        n = len(fleet.vehicles[0].params.specs)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
                                stdin=subprocess.DEVNULL, env=env)  # fmt: skip
        lines: list[str] = []
        timer = threading.Timer(60.0, proc.kill)  # MAVProxy keeps running: stop it once the download is done
        timer.start()
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.append(line)
                if "parameters" in line and "Received" in line:
                    break
        finally:
            timer.cancel()
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
        assert any(f"Received {n} parameters" in x for x in lines), "".join(lines[-50:])
        assert wait_until(lambda: (tmp_path / "mav.parm").exists(), 5)
        saved = (tmp_path / "mav.parm").read_text()
        names = {line.split()[0] for line in saved.splitlines() if line.strip() and not line.startswith("#")}
        assert len(names) == n and {"MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "MAV_SYS_ID"} <= names


def test_native_mavsdk_sees_every_vehicle_on_the_gcs_port_and_flies_one():
    ports = fleet_ports(3)
    with Fleet(FleetConfig(vehicles=3, speed=2.0, **ports)) as fleet:
        r = _run_client(["client_native_multi.py", str(ports["gcs_port"]), "3", "2"])
        assert r["ids"] == [1, 2, 3] and r["uids"] == 3 and r["alt"] > 2.0
        assert [v.armed for v in fleet.vehicles] == [False, True, False]
        t, state = fleet.snapshot()
        assert state.landed[0] and state.landed[2] and not state.landed[1]
