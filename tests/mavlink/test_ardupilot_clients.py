"""`--autopilot ardupilot` with MAVProxy, in a mixed fleet beside PX4, under garbage input, and from the CLI."""

from __future__ import annotations

import math
import random
import subprocess
import sys
import time

import numpy as np
import pytest
from clients import mavproxy_param_fetch, vehicles
from proc_helpers import PATIENCE
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import fleet_ports, flood
from test_ardupilot import GUIDED, POS_MASK, APClient
from test_ardupilot import ardupilot as ardupilot  # noqa: F401 (the fixture)
from test_sitl_protocol import _hostile_datagrams

from flycam_sitl.apps.sitl.process import wait_until


@pytest.mark.slow
def test_mavproxy_requests_streams_and_loads_all_parameters(tmp_path):
    with vehicles(1, speed=1.0, autopilot=("ardupilot",)) as (fleet, port):
        n = len(fleet.vehicles[0].params.specs)
        text = mavproxy_param_fetch(port, tmp_path)
        assert f"Received {n} parameters" in text, text[-3000:]
        assert "STABILIZE" in text  # MAVProxy names the mode from the Copter mode number
        # MAVProxy asked for its streams with REQUEST_DATA_STREAM (SR0_ parameters set), as it does with ArduCopter
        v = fleet.vehicles[0]
        assert v.params["SR0_POSITION"] > 0 and v.params["SR0_EXTRA1"] > 0
        assert wait_until(lambda: (tmp_path / "mav.parm").exists(), 5)
        saved = (tmp_path / "mav.parm").read_text()
        names = {line.split()[0] for line in saved.splitlines() if line.strip() and not line.startswith("#")}
        assert len(names) == n and {"RTL_ALT", "GUID_TIMEOUT", "SYSID_THISMAV", "WPNAV_SPEED"} <= names


def test_mixed_fleet_px4_and_ardupilot(ardupilot):
    fleet, c = ardupilot(3, ("px4", "ardupilot"), link="gcs")
    fleet.start()
    hbs = [c.heartbeat(s) for s in (1, 2, 3)]
    assert [(h.autopilot, h.type) for h in hbs] == [(12, 2), (3, 2), (12, 2)]
    assert hbs[0].custom_mode == fleet.vehicles[0].mode.custom_mode and hbs[1].custom_mode == 0
    c.wait(lambda: c.count("ATTITUDE", 1) > 5 and c.count("ATTITUDE", 3) > 5, 5, "PX4 streams unasked")
    assert c.count("ATTITUDE", 2) == 0 and c.count("LOCAL_POSITION_NED", 2) == 0
    assert [type(v.personality).__name__ for v in fleet.vehicles] == ["PX4", "ArduCopter", "PX4"]
    assert "MIS_TAKEOFF_ALT" in fleet.vehicles[0].params and "RTL_ALT" in fleet.vehicles[1].params
    assert fleet.vehicles[1].params["SYSID_THISMAV"] == 2 and fleet.vehicles[2].params["MAV_SYS_ID"] == 3
    # the ArduPilot vehicle's streams are its own, per link (SR1_ = the GCS link)
    px4_attitude = fleet.streams.interval_us(0, 1, 30)
    c.send(2, mavlink.MAVLink_request_data_stream_message(2, 1, 0, 5, 1))
    c.wait(lambda: c.count("ATTITUDE", 2) > 3 and c.count("AHRS", 2) > 3, 5, "ArduPilot streams asked")
    assert fleet.vehicles[1].params["SR1_EXTRA1"] == 5 and fleet.vehicles[1].params["SR0_EXTRA1"] == 0
    assert c.count("AHRS", 1) == 0 and fleet.streams.interval_us(0, 1, 30) == px4_attitude
    _, state = fleet.snapshot()
    assert np.isfinite(state.data).all()


@pytest.mark.slow
def test_hostile_input_never_breaks_an_ardupilot_vehicle(ardupilot):
    fleet, c = ardupilot(2, link="gcs", params={"SIM_ARM_DELAY": 0.0})
    fleet.start()
    c.heartbeat(1)
    c.heartbeat(2)
    c.send(1, mavlink.MAVLink_request_data_stream_message(1, 1, 0, 10, 1))
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
    assert c.command(400, 1) == 0
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3) == 0
    c.wait(lambda: fleet.arrays.position(0)[2] < -2.8, 20, "takeoff")
    target = (1.0, 0.5, -3.0)
    c.send(1, mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, POS_MASK, *target, 0, 0, 0, 0, 0, 0,
                                                                    0, 0))  # fmt: skip
    c.wait(lambda: math.dist(fleet.arrays.position(0), target) < 0.2, 15, "at the target")
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    good = [m.pack(mav) for m in (
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_request_data_stream_message(1, 1, 0, 10, 1),
        mavlink.MAVLink_param_request_list_message(1, 1),
    )]  # fmt: skip
    rng = random.Random(4321)
    datagrams = _hostile_datagrams(rng, good, 1)
    for _ in range(500):  # data-stream requests with every id, rate and start/stop value
        sid, rate, start = rng.randrange(256), rng.randrange(65536), rng.randrange(256)
        m = mavlink.MAVLink_request_data_stream_message(1, 1, sid, rate, start)
        datagrams.append(m.pack(mav))
    rng.shuffle(datagrams)
    st = fleet.links[0][1].stats
    in0 = st.datagrams_in
    v2_in = fleet.links[1][1].stats.datagrams_in
    hb0 = c.count("HEARTBEAT", 1)
    sock, addr = c.m.port, c.addr[1]
    flood(lambda d: sock.sendto(d, addr), datagrams, lambda: st.datagrams_in)
    time.sleep(1.5)
    assert st.datagrams_in - in0 >= 10_000 and st.bad_frames > 1000
    assert fleet.vehicles[0].counts["bad_setpoint"] > 500
    assert c.count("HEARTBEAT", 1) > hb0 and c.count("HEARTBEAT", 2) > 0
    _, state = fleet.snapshot()
    assert np.isfinite(state.data).all() and np.isfinite(fleet.arrays.setpoint.data).all()
    v = fleet.vehicles[0]
    assert v.mode.name == "GUIDED" and v.armed and math.dist(fleet.arrays.position(0), target) < 0.3
    assert all(0 <= v.params[f"SR1_{s}"] <= 50 for s in ("RAW_SENS", "EXTRA1", "POSITION"))
    assert fleet.links[1][1].stats.datagrams_in == v2_in and not fleet.vehicles[1].armed


@pytest.mark.slow
def test_cli_autopilot_option():
    bad = subprocess.run([sys.executable, "-m", "flycam_sitl", "sitl", "--autopilot", "px4,apm"],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "--autopilot" in bad.stderr and "px4|ardupilot" in bad.stderr
    ports = fleet_ports(2)
    args = ["--vehicles", "2", "--autopilot", "ardupilot,px4"]
    for name, port in ports.items():
        args += ["--" + name.replace("_", "-"), str(port)]
    c = APClient(ports["gcs_port"])
    proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "sitl", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert proc.stdout is not None
        # the start-up's outcome first (seconds to a minute on a loaded machine), then the heartbeats
        ready = next((line for line in proc.stdout if line.startswith("fleet ready")), "")
        assert ready.startswith("fleet ready: 2 vehicles (ardupilot,px4)"), (ready, proc.poll())
        assert [c.heartbeat(s).autopilot for s in (1, 2)] == [3, 12]
    finally:
        proc.terminate()
        _out, err = proc.communicate(timeout=PATIENCE * 60)
        c.close()
    assert proc.returncode == 0, err[-2000:]
