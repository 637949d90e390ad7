"""Protocol details against a running fleet: params, message intervals, target filtering, mission, timesync,
identity, signing, tlog, hostile input."""

from __future__ import annotations

import math
import random
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import POS_YAW_MASK, MockGCS, fleet_ports, flood

from flycam_sitl.adapters.mavlink.params import decode_value, encode_value
from flycam_sitl.apps.sitl import Fleet, FleetConfig

INT32, REAL32 = 6, 9


def _param(gcs: MockGCS, sysid: int, name: str):  # type: ignore[no-untyped-def]
    return gcs.params[sysid].get(name)


def test_param_round_trip_bytewise(make_fleet):
    fleet, gcs, _ = make_fleet(2)
    gcs.wait_heartbeat(1)
    gcs.send(1, mavlink.MAVLink_param_request_list_message(1, 1))
    n = len(fleet.vehicles[0].params.specs)
    gcs.wait(lambda: len(gcs.params[1]) == n, 5, "all parameters")
    names = [m for m in gcs.params[1]]
    assert names == sorted(names) and {"MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "COM_OF_LOSS_T", "MAV_SYS_ID"} <= set(names)
    assert any(name.startswith("FC_LEE") for name in names)
    assert {m.param_index for m in gcs.params[1].values()} == set(range(n))
    sysid = gcs.params[1]["MAV_SYS_ID"]
    assert sysid.param_type == INT32 and decode_value(sysid.param_value, INT32) == 1.0
    assert sysid.param_value != 1.0  # bytewise, not a C cast
    assert not gcs.params[2]  # vehicle 2 was not asked
    # REAL32 set + echo; the value is used by NAV_TAKEOFF with NaN altitude
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 4.0, REAL32))
    gcs.wait(lambda: _param(gcs, 1, "MIS_TAKEOFF_ALT").param_value == 4.0, 3, "echo")
    # INT32 set with bytewise encoding
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"FC_SP_PROPAGATE", encode_value(0, INT32), INT32))
    gcs.wait(lambda: decode_value(_param(gcs, 1, "FC_SP_PROPAGATE").param_value, INT32) == 0.0, 3, "int echo")
    # read back by name and by index
    gcs.params[1].clear()
    idx = fleet.vehicles[0].params.index["MIS_TAKEOFF_ALT"]
    gcs.send(1, mavlink.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1))
    gcs.send(1, mavlink.MAVLink_param_request_read_message(1, 1, b"", idx))
    gcs.wait(lambda: "COM_OF_LOSS_T" in gcs.params[1] and "MIS_TAKEOFF_ALT" in gcs.params[1], 3, "reads")
    assert gcs.params[1]["MIS_TAKEOFF_ALT"].param_value == 4.0
    # unknown names are not created; out-of-range and NaN values are refused
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"NOT_A_PARAM", 1.0, REAL32))
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", math.nan, REAL32))
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 1e9, REAL32))
    gcs.wait(lambda: any("NOT_A_PARAM" in t for t in gcs.statustext[1]), 3, "unknown param warning")
    time.sleep(0.3)
    assert "NOT_A_PARAM" not in fleet.vehicles[0].params.index
    assert fleet.vehicles[0].params["COM_OF_LOSS_T"] == 1.0
    assert fleet.vehicles[0].params["MIS_TAKEOFF_ALT"] == 4.0
    assert fleet.vehicles[1].params["MIS_TAKEOFF_ALT"] == 2.5  # per vehicle
    assert gcs.arm(1) == 0
    assert gcs.command(1, 22, *[math.nan] * 7) == 0
    gcs.wait(lambda: fleet.vehicles[0].mode.name == "HOLD" and fleet.arrays.position(0)[2] < -3.9, 15, "4 m")
    assert abs(fleet.arrays.position(0)[2] + 4.0) < 0.1


def test_airframe_parameter_changes_only_that_vehicle(make_fleet):
    fleet, gcs, _ = make_fleet(2)
    gcs.wait_heartbeat(1)
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"FC_MASS", 2.5, REAL32))
    gcs.wait(lambda: _param(gcs, 1, "FC_MASS") and _param(gcs, 1, "FC_MASS").param_value == 2.5, 3, "mass echo")
    time.sleep(0.1)
    assert fleet.arrays.params[0, 0] == 2.5 and fleet.arrays.params[1, 0] == 2.0
    assert fleet._airframe_groups is not None and len(fleet._airframe_groups) == 2
    for s in (1, 2):
        gcs.wait_heartbeat(s)
        assert gcs.arm(s) == 0 and gcs.command(s, 22, *[math.nan] * 7) == 0
    gcs.wait(lambda: all(fleet.vehicles[i].mode.name == "HOLD" for i in (0, 1)) and
             fleet.arrays.position(0)[2] < -2.4 and fleet.arrays.position(1)[2] < -2.4, 15, "both flew")  # fmt: skip


def _rate(gcs: MockGCS, mtype: str, seconds: float) -> float:
    """Messages per sim second over a wall window (from time_boot_ms)."""
    c0, t0 = gcs.count(1, mtype), gcs.get(1, "GLOBAL_POSITION_INT").time_boot_ms
    time.sleep(seconds)
    c1, t1 = gcs.count(1, mtype), gcs.get(1, "GLOBAL_POSITION_INT").time_boot_ms
    return (c1 - c0) / max((t1 - t0) / 1000.0, 1e-3)


def test_set_message_interval_changes_rates(make_fleet):
    fleet, gcs, _ = make_fleet(1, link="api", speed=3.0)  # rates are per sim second; 3x shortens the windows
    gcs.wait(lambda: gcs.get(1, "GLOBAL_POSITION_INT"), 5, "position")
    assert 40 <= _rate(gcs, "ATTITUDE", 0.5) <= 60  # default 50 Hz on the API link
    assert gcs.command(1, 511, 30, 100_000) == 0  # ATTITUDE at 10 Hz
    time.sleep(0.1)
    assert 7 <= _rate(gcs, "ATTITUDE", 0.7) <= 13
    assert gcs.command(1, 511, 30, -1) == 0  # off
    time.sleep(0.1)
    assert _rate(gcs, "ATTITUDE", 0.4) == 0
    assert gcs.command(1, 511, 105, 20_000) == 0  # HIGHRES_IMU (off by default) at 50 Hz
    assert gcs.command(1, 511, 30, 0) == 0  # back to default
    time.sleep(0.1)
    assert 40 <= _rate(gcs, "ATTITUDE", 0.5) <= 60
    assert 40 <= _rate(gcs, "HIGHRES_IMU", 0.5) <= 60
    imu = gcs.get(1, "HIGHRES_IMU")
    assert abs(imu.zacc + 9.81) < 0.3  # at rest: specific force is -g along body z (FRD)
    gcs.keep.add("MESSAGE_INTERVAL")
    assert gcs.command(1, 510, 105) == 0
    gcs.wait(lambda: any(m.message_id == 105 and m.interval_us == 20_000 for m in gcs.messages), 3, "interval")
    assert gcs.command(1, 511, 9999, 1000) == 4  # not a stream: FAILED, as PX4
    assert gcs.command(1, 511, math.nan, 1000) == 2


def test_target_filtering(make_fleet):
    fleet, gcs, _ = make_fleet(2)
    gcs.wait_heartbeat(1)
    gcs.wait_heartbeat(2)
    before = fleet.vehicles[0].counts["ignored_target"]
    # vehicle 1's socket gets commands and setpoints addressed to vehicle 2 (and a camera component)
    gcs.acks.clear()
    gcs.send(1, mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    gcs.send(1, mavlink.MAVLink_command_long_message(1, 100, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    gcs.send(1, gcs.position_target(2, POS_YAW_MASK, (0, 0, -5), target=2))
    gcs.send(1, mavlink.MAVLink_param_request_list_message(2, 1))
    time.sleep(0.5)
    assert not gcs.acks and not gcs.params[1] and not gcs.params[2]
    assert fleet.vehicles[0].counts["ignored_target"] - before == 4
    assert not fleet.vehicles[0].armed and not fleet.vehicles[1].armed
    assert fleet.vehicles[0].last_sp_sim == -math.inf and fleet.vehicles[1].last_sp_sim == -math.inf
    # broadcast (target 0) and own target are served
    assert gcs.command(1, 400, 1.0, target=0) == 0
    assert fleet.vehicles[0].armed and not fleet.vehicles[1].armed


def test_mission_timesync_identity_and_ping(make_fleet):
    fleet, gcs, _ = make_fleet(2)
    for s in (1, 2):
        gcs.wait_heartbeat(s)
    gcs.keep |= {"MISSION_COUNT", "MISSION_ACK", "MISSION_REQUEST_INT", "TIMESYNC", "AUTOPILOT_VERSION", "PING",
                 "HOME_POSITION"}  # fmt: skip
    gcs.send(1, mavlink.MAVLink_mission_request_list_message(1, 1, 0))
    gcs.wait(lambda: any(m.get_type() == "MISSION_COUNT" and m.count == 0 for m in gcs.messages), 3, "count 0")
    # upload 2 items, list again, clear
    gcs.send(1, mavlink.MAVLink_mission_count_message(1, 1, 2, 0))
    for seq in (0, 1):
        gcs.wait(lambda seq=seq: any(m.get_type() == "MISSION_REQUEST_INT" and m.seq == seq for m in gcs.messages), 3)
        gcs.send(1, mavlink.MAVLink_mission_item_int_message(1, 1, seq, 6, 16, 0, 1, 0, 0, 0, 0,
                                                             473977420, 85455940, 10.0, 0))  # fmt: skip
    gcs.wait(lambda: any(m.get_type() == "MISSION_ACK" and m.type == 0 for m in gcs.messages), 3, "upload ack")
    assert fleet.vehicles[0].mission.count() == 2 and fleet.vehicles[1].mission.count() == 0
    gcs.send(1, mavlink.MAVLink_mission_clear_all_message(1, 1, 0))
    gcs.wait(lambda: fleet.vehicles[0].mission.count() == 0, 3, "cleared")
    # TIMESYNC request answered with our clock, ts1 echoed
    gcs.send(1, mavlink.MAVLink_timesync_message(0, 123456789))
    ts = gcs.wait(lambda: [m for m in gcs.messages if m.get_type() == "TIMESYNC" and m.ts1 == 123456789], 3)
    assert ts[0].tc1 > 0
    # AUTOPILOT_VERSION: distinct uid per vehicle, PX4 capabilities
    for s in (1, 2):
        assert gcs.command(s, 512, 148) == 0
        assert gcs.command(s, 520, 1) == 0
    gcs.wait(lambda: {m.get_srcSystem() for m in gcs.messages if m.get_type() == "AUTOPILOT_VERSION"} == {1, 2}, 3)
    uids = {m.get_srcSystem(): m.uid for m in gcs.messages if m.get_type() == "AUTOPILOT_VERSION"}
    assert uids[1] != uids[2]
    caps = next(m.capabilities for m in gcs.messages if m.get_type() == "AUTOPILOT_VERSION")
    assert caps & 16 and caps & 8192 and caps & 128  # bytewise params, MAVLink 2, position targets
    assert gcs.command(1, 512, 242) == 0  # HOME_POSITION on request
    gcs.wait(lambda: any(m.get_type() == "HOME_POSITION" for m in gcs.messages), 3)
    assert gcs.command(1, 512, 77777) == 2
    gcs.send(1, mavlink.MAVLink_ping_message(42, 7, 0, 0))
    gcs.wait(lambda: any(m.get_type() == "PING" and m.seq == 7 and m.target_system == 245 for m in gcs.messages), 3)
    home1, home2 = gcs.get(1, "GLOBAL_POSITION_INT"), gcs.get(2, "GLOBAL_POSITION_INT")
    assert abs(home1.lat - 473977420) < 100 and home2.lon > home1.lon  # vehicle 2 spawned 3 m east


def test_signing_accepts_key_rejects_others(tmp_path, caplog):
    key = bytes(range(32))
    ports = fleet_ports(1)
    good = MockGCS(ports["gcs_port"], key=key)
    fleet = Fleet(FleetConfig(vehicles=1, signing_key=key, **ports)).start()
    try:
        good.wait_heartbeat(1)
        assert good.arm(1) == 0
        assert good.arm(1, arm=False) == 0
        good.close()
        for other in (None, b"\x01" * 32):
            gcs = MockGCS(ports["gcs_port"], key=other)
            try:
                gcs.wait_heartbeat(1)
                hb = gcs.get(1, "HEARTBEAT")
                assert hb.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED  # the vehicle signs everything
                rejected = fleet.links[0][1].stats.bad_signature
                try:
                    gcs.command(1, 400, 1.0, timeout=1.0)
                    raise AssertionError("unsigned/badly signed command was acknowledged")
                except AssertionError as exc:
                    assert "no COMMAND_ACK" in str(exc)
                assert not fleet.vehicles[0].armed
                assert fleet.links[0][1].stats.bad_signature > rejected
            finally:
                gcs.close()
        good.wait(lambda: "missing or wrong signature" in caplog.text, 3, "rejections counted in a log line")
    finally:
        fleet.close()


def test_tlog_readable_by_mavlogdump(tmp_path):
    ports = fleet_ports(2)
    gcs = MockGCS(ports["gcs_port"])
    fleet = Fleet(FleetConfig(vehicles=2, tlog_dir=tmp_path, speed=2.0, **ports)).start()
    try:
        gcs.wait_heartbeat(1)
        assert gcs.arm(1) == 0
        time.sleep(1.2)
    finally:
        fleet.close()
        gcs.close()
    path = tmp_path / "vehicle_001.tlog"
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "HEARTBEAT,COMMAND_LONG,"
                          "COMMAND_ACK", str(path)], capture_output=True, text=True, timeout=60)  # fmt: skip
    if out.returncode != 0 or not out.stdout:  # older layouts ship mavlogdump as a script only
        out = subprocess.run(["mavlogdump.py", "--types", "HEARTBEAT,COMMAND_LONG,COMMAND_ACK", str(path)],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert sum("HEARTBEAT" in x for x in lines) >= 2
    assert any("COMMAND_LONG" in x and "command : 400" in x for x in lines)  # incoming traffic is logged too
    assert any("COMMAND_ACK" in x for x in lines)
    assert (tmp_path / "vehicle_002.tlog").stat().st_size > 0


def _hostile_datagrams(rng: random.Random, good: list[bytes], sysid: int) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    nan, inf = math.nan, math.inf
    bad_values = [nan, inf, -inf, 1e30, -1e30, 3.4e38]
    out: list[bytes] = []

    def pack(m: mavlink.MAVLink_message) -> bytes:
        b = m.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return b

    for k in range(10_500):
        kind = k % 10
        if kind == 0:
            out.append(rng.randbytes(rng.randrange(1, 300)))
        elif kind == 1:
            g = rng.choice(good)
            out.append(g[: rng.randrange(1, len(g))])  # truncated
        elif kind == 2:
            g = bytearray(rng.choice(good))
            for _ in range(rng.randrange(1, 4)):
                g[rng.randrange(len(g))] ^= 1 << rng.randrange(8)
            out.append(bytes(g))  # bit flips
        elif kind == 3:
            # every vector field is bad, so whatever the mask selects is malformed
            v = [rng.choice(bad_values) for _ in range(9)] + [rng.choice(bad_values + [0.0]), rng.uniform(-1, 1)]
            mask = rng.choice([0, 2552, 2503, 2496, 3576, 7])
            out.append(pack(mavlink.MAVLink_set_position_target_local_ned_message(0, sysid, 1, 1, mask, *v)))
        elif kind == 4:
            q = [rng.choice(bad_values), 0.0, 0.0, 0.0]
            out.append(pack(mavlink.MAVLink_set_attitude_target_message(0, sysid, 1, rng.choice([0, 7, 128]), q,
                                                                        nan, inf, 0.0, rng.choice([nan, 2.0, -1.0]))))
        elif kind == 5:
            cmd = rng.choice([400, 22, 21, 176, 511, 512, 520, 510])
            p = [rng.choice(bad_values) for _ in range(7)]
            p[rng.randrange(7)] = rng.choice([inf, -inf])  # all-NaN would be a valid "defaults" command
            out.append(pack(mavlink.MAVLink_command_long_message(sysid, 1, cmd, 0, *p)))
        elif kind == 6:
            cmd = rng.choice([400, 22, 176])
            out.append(pack(mavlink.MAVLink_command_long_message(sysid + 1, 1, cmd, 0, 1, 0, 0, 0, 0, 0, 0)))
        elif kind == 7:
            out.append(pack(mavlink.MAVLink_param_set_message(sysid, 1, rng.randbytes(16), rng.choice(bad_values),
                                                              rng.randrange(0, 12))))  # fmt: skip
        elif kind == 8:
            out.append(b"".join(rng.choice(good) for _ in range(rng.randrange(2, 30))) + rng.randbytes(7))
        else:
            g = bytearray(rng.choice(good))
            g[1] = rng.randrange(256)  # wrong length byte
            out.append(bytes(g))
    return out


@pytest.mark.slow
def test_hostile_input_never_breaks_a_vehicle(make_fleet):
    fleet, gcs, _ = make_fleet(2, link="gcs")
    for s in (1, 2):
        gcs.wait_heartbeat(s)
    # vehicle 1 flies offboard at a known point while it is attacked
    assert gcs.arm(1) == 0
    assert gcs.command(1, 22, *[math.nan] * 7) == 0
    gcs.wait(lambda: fleet.vehicles[0].mode.name == "HOLD" and fleet.arrays.position(0)[2] < -2.4, 15, "takeoff")
    target = (1.0, 0.5, -3.0)
    gcs.stream(1, lambda: gcs.position_target(1, POS_YAW_MASK, target))
    gcs.wait(lambda: gcs.offboard(1), 5, "offboard")
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    good = [m.pack(mav) for m in (
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_timesync_message(0, 5),
        mavlink.MAVLink_param_request_list_message(1, 1),
    )]  # fmt: skip
    rng = random.Random(1234)
    datagrams = _hostile_datagrams(rng, good, 1)
    assert len(datagrams) >= 10_000
    gcs.gcs_heartbeat = False  # from here on only the hostile datagrams (vehicle 2 must receive nothing)
    time.sleep(0.3)
    hb0 = gcs.count(1, "HEARTBEAT")
    acks0 = len(gcs.acks)
    v2_in = fleet.links[1][1].stats.datagrams_in
    st = fleet.links[0][1].stats
    in0 = st.datagrams_in
    flood(lambda d: gcs.send_raw(1, d), datagrams, lambda: st.datagrams_in)
    time.sleep(1.5)
    assert st.datagrams_in - in0 >= 10_000 and st.bad_frames > 1000
    assert fleet.vehicles[0].counts["bad_setpoint"] > 500
    assert gcs.count(1, "HEARTBEAT") > hb0 and gcs.count(2, "HEARTBEAT") > 0  # still streaming
    t, state = fleet.snapshot()
    assert np.isfinite(state.data).all() and np.isfinite(fleet.arrays.setpoint.data).all()
    # malformed setpoints were never applied: vehicle 1 is still at its target, in offboard, armed
    assert fleet.vehicles[0].mode.name == "OFFBOARD" and fleet.vehicles[0].armed
    assert math.dist(fleet.arrays.position(0), target) < 0.3
    # malformed commands were answered DENIED (or UNSUPPORTED), never ACCEPTED with a non-finite effect
    results = {a.result for a in gcs.acks[acks0:]}
    assert 2 in results
    # vehicle 2 untouched
    assert fleet.links[1][1].stats.datagrams_in == v2_in and not fleet.vehicles[1].armed
    assert math.dist(fleet.arrays.position(1), (0, 0, 0)) < 1e-9
    gcs.stream(1, None)


def test_struct_level_garbage_on_api_link(make_fleet):
    """Datagrams that are valid frames of unknown ids and over-long payloads are dropped silently."""
    fleet, gcs, _ = make_fleet(1, link="api")
    gcs.wait_heartbeat(1)
    hdr = struct.pack("<BBBBBBBHB", 0xFD, 5, 0, 0, 0, 245, 190, 0xFFFF, 0xFF) + b"\x00" * 7
    for _ in range(200):
        gcs.send_raw(1, hdr)
        gcs.send_raw(1, b"\xfd" * 2000)
        time.sleep(0.001)
    time.sleep(0.3)
    assert fleet.links[0][0].stats.datagrams_in >= 300
    assert gcs.arm(1) == 0


def test_auto_disarm_without_takeoff_and_ftp_nak(make_fleet):
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"COM_DISARM_PRFLT", 2.0, REAL32))
    gcs.wait(lambda: fleet.vehicles[0].params["COM_DISARM_PRFLT"] == 2.0, 3, "param")
    assert gcs.arm(1) == 0
    gcs.wait(lambda: not fleet.vehicles[0].armed, 5, "preflight auto-disarm")
    assert 2.0 <= fleet.vehicles[0].armed_total <= 2.15  # sim seconds armed (timers run at 10 Hz)
    # the STATUSTEXT saying why is on its way over UDP when the in-process state already shows the disarm: wait for it
    gcs.wait(lambda: any("preflight" in t for t in gcs.statustext[1]), 3, "the preflight auto-disarm STATUSTEXT")
    # MAVLink FTP: an OpenFileRO of the parameter file is NAKed at once (FileNotFound), not left to time out
    gcs.keep.add("FILE_TRANSFER_PROTOCOL")
    req = struct.pack("<HBBBBBBI", 7, 0, 4, 16, 0, 0, 0, 0) + b"@PARAM/param.pck"
    gcs.send(1, mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(req.ljust(251, b"\0"))))
    m = gcs.wait(lambda: [x for x in gcs.messages if x.get_type() == "FILE_TRANSFER_PROTOCOL"], 3, "ftp reply")[0]
    seq, _, opcode, size, req_op = struct.unpack_from("<HBBBB", bytes(m.payload))
    assert (seq, opcode, size, req_op, m.payload[12]) == (8, 129, 1, 4, 10)


def test_get_home_position_is_answered_as_request_message_242(make_fleet):
    fleet, gcs, _ = make_fleet(1)
    gcs.wait_heartbeat(1)
    assert gcs.command(1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HOME_POSITION, -1) == 0
    time.sleep(0.1)
    n = gcs.counts[(1, "HOME_POSITION")]
    time.sleep(2.5)  # the 0.5 Hz stream is off
    assert gcs.counts[(1, "HOME_POSITION")] == n
    assert gcs.command(1, mavlink.MAV_CMD_GET_HOME_POSITION) == mavlink.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: gcs.counts[(1, "HOME_POSITION")] > n, 2, "HOME_POSITION for MAV_CMD_GET_HOME_POSITION (410)")
