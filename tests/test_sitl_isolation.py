"""The SITL isolates a bad vehicle (issue 11, section 1): a vehicle whose row goes non-finite, or whose message
handler raises, is frozen and disarmed with a STATUSTEXT and a log line, its row kept finite and its links alive
(it answers, in EMERGENCY), while the other vehicles fly on bit-identically to a run without the fault.

The fleet is stepped frame by frame in this process (``Fleet.step_frame``, no wall clock), so two runs are exactly
comparable; its telemetry goes out over real UDP to a pymavlink peer listening on the bad vehicle's API port."""

from __future__ import annotations

import logging
import socket
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.isolation import (
    POSITION_LIMIT_M,
    RATE_LIMIT_RADPS,
    SPEED_LIMIT_MPS,
    _good,
    _good_numpy,
)
from flycam_sitl.core.setpoint import SETPOINT_SIZE
from flycam_sitl.core.state import SL_OMEGA, SL_V, SL_X, STATE_SIZE
from flycam_sitl.testing import fleet_ports

N = 3
BAD = 1  # index of the vehicle that goes bad
BOOT_FRAMES = 600  # 6 s: past PX4's preflight window (arming refused before)
FAULT_FRAME = BOOT_FRAMES + 700  # climbing (PX4 sits 3.5-4.5 s on the ground after NAV_TAKEOFF: spool-up, ramp)
FRAMES = FAULT_FRAME + 250
Fault = Callable[[Fleet], None]


def _message(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """``msg`` as a vehicle receives it: packed by a ground station (sysid 255) and parsed back."""
    out = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    parsed = mavlink.MAVLink(None)
    return parsed.decode(bytearray(msg.pack(out)))


def _command(sysid: int, command: int, *params: float) -> mavlink.MAVLink_message:
    p = [*params, *[0.0] * (7 - len(params))]
    return _message(mavlink.MAVLink_command_long_message(sysid, 1, command, 0, *p))


def _nan_row(fleet: Fleet) -> None:
    fleet.arrays.state.data[BAD, 0] = np.nan


def _raising_handler(fleet: Fleet) -> None:
    def broken(msg: mavlink.MAVLink_message, link_index: int) -> bool:
        raise RuntimeError("injected handler bug")

    fleet.vehicles[BAD].router.route = broken  # type: ignore[method-assign]
    link, handler = next((ln, h) for ln, h in fleet._handlers if ln is fleet.links[BAD][0])
    handler(_command(fleet.vehicles[BAD].sysid, mavlink.MAV_CMD_REQUEST_MESSAGE, 0.0))
    assert link is fleet.links[BAD][0]


def _fly(fault: Fault | None, peer: socket.socket | None = None) -> tuple[np.ndarray, Fleet, list[Any]]:
    """Every vehicle arms and takes off at BOOT_FRAMES; ``fault`` hits vehicle BAD at FAULT_FRAME. Returns the state
    rows of every frame, (FRAMES, N, STATE_SIZE), the (closed) fleet and what ``peer`` heard from vehicle BAD."""
    ports = fleet_ports(N)
    if peer is not None:
        peer.bind(("127.0.0.1", ports.api_port(BAD)))
    fleet = Fleet(FleetConfig(vehicles=N, **ports.as_dict()))
    rows = []
    heard: list[Any] = []
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    try:
        for frame in range(FRAMES):
            if frame == BOOT_FRAMES:
                for v in fleet.vehicles:
                    v.handle(_command(v.sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), 0)
                    v.handle(_command(v.sysid, mavlink.MAV_CMD_NAV_TAKEOFF, *[0.0] * 6, 490.0 + 2 * v.index), 0)
            if frame == FAULT_FRAME - 1:  # a ground station on the API link (PX4 sends STATUSTEXT only to one)
                fleet.vehicles[BAD].handle(_message(mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3)), 0)
            if frame == FAULT_FRAME and fault is not None:
                fault(fleet)
            fleet.step_frame()
            rows.append(fleet.arrays.state.data.copy())
            if peer is not None:
                heard += _heard(peer, parser, fleet.vehicles[BAD].sysid)
    finally:
        fleet.close()
    return np.array(rows), fleet, heard


def _heard(peer: socket.socket, parser: mavlink.MAVLink, sysid: int) -> list[Any]:
    peer.settimeout(0.0)
    out = []
    while True:
        try:
            data = peer.recv(65535)
        except (BlockingIOError, TimeoutError):
            return out
        out += [m for m in parser.parse_buffer(data) or [] if m.get_srcSystem() == sysid]


@pytest.mark.parametrize("fault, reason", [(_nan_row, "state non-finite"),
                                           (_raising_handler, "RuntimeError in its COMMAND_LONG handler")])  # fmt: skip
def test_a_bad_vehicle_is_frozen_and_the_others_fly_on_bit_identically(
        fault: Fault, reason: str, caplog: pytest.LogCaptureFixture) -> None:  # fmt: skip
    clean, _, _ = _fly(None)
    with caplog.at_level(logging.INFO, logger="flycam_sitl"), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        faulty, fleet, heard = _fly(fault, peer)
    others = [i for i in range(N) if i != BAD]
    assert np.array_equal(faulty[:, others], clean[:, others])  # bit for bit, every frame
    assert -clean[-1, others, SL_X.start + 2].min() > 1.0  # ... and they were flying: past 1 m (take-offs to 2, 6 m)
    assert np.isfinite(faulty).all()
    after = faulty[FAULT_FRAME:, BAD]
    assert np.array_equal(after, np.repeat(after[:1], len(after), axis=0))  # frozen from the fault on
    assert -after[0, SL_X.start + 2] > 0.5  # where it was (in the air), not reset to the ground
    v = fleet.vehicles[BAD]
    assert v.isolated and v.crashed and not v.armed
    assert fleet.isolation.isolated == [BAD] and fleet.isolation.reasons[BAD] == reason
    assert all(not w.isolated and w.armed for w in fleet.vehicles if w.index != BAD)
    logs = [r.getMessage() for r in caplog.records]
    assert sum(f"vehicle {v.sysid}: isolated ({reason})" in m for m in logs) == 1, logs[-10:]
    assert any(m.startswith(f"vehicle {v.sysid}: Emergency: {reason[:20]}") for m in logs), logs[-10:]
    # its links stayed alive: it kept streaming, said why, and reports EMERGENCY
    texts = [str(m.text).rstrip("\x00") for m in heard if m.get_type() == "STATUSTEXT"]
    heard = heard[-300:]  # well after the fault
    assert any(t.startswith("Emergency:") for t in texts), texts
    beats = [m for m in heard if m.get_type() == "HEARTBEAT"]
    assert beats[-1].system_status == mavlink.MAV_STATE_EMERGENCY
    assert not beats[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    positions = [m for m in heard if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(positions) > 20 and abs(positions[-1].z - after[0, SL_X.start + 2]) < 0.01  # frozen, reported
    assert positions[-1].vz == 0.0


def test_an_isolated_vehicle_answers_refuses_to_arm_and_a_reboot_releases_it() -> None:
    ports = fleet_ports(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", ports.api_port(0)))
        parser = mavlink.MAVLink(None)
        fleet = Fleet(FleetConfig(vehicles=1, **ports.as_dict()))
        try:
            for _ in range(BOOT_FRAMES):
                fleet.step_frame()
            fleet.arrays.state.data[0, 4] = 1e9  # exploded: a velocity of 1e9 m/s
            fleet.step_frame()
            v = fleet.vehicles[0]
            assert v.isolated and fleet.isolation.reasons[0] == "state exploded"
            assert np.abs(fleet.arrays.state.data[0]).max() < 10.0  # the last good row: on the ground, at rest
            _heard(peer, parser, v.sysid)
            v.handle(_command(v.sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), 0)
            fleet.links[0][0].flush()
            acks = [m for m in _heard(peer, parser, v.sysid) if m.get_type() == "COMMAND_ACK"]
            assert [(a.command, a.result) for a in acks] == [(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                                             mavlink.MAV_RESULT_DENIED)]  # answers; reboot required
            assert not v.armed
            v.handle(_command(v.sysid, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0), 0)
            for _ in range(400):  # 2 s of reboot silence, then back on the ground
                fleet.step_frame()
            assert not v.isolated and not v.crashed and fleet.isolation.isolated == []
            assert np.isfinite(fleet.arrays.state.data).all() and fleet.isolation.count == 1
        finally:
            fleet.close()


def test_compiled_row_check_is_the_numpy_definition() -> None:
    """_good (one compiled pass) says of every row what _good_numpy's reductions say: NaN, +-inf anywhere in the state
    or setpoint row, position, speed and body rate at, just beyond and far beyond their limits, either sign."""
    rng = np.random.default_rng(3)
    n = 4000
    st = rng.normal(0.0, 10.0, (n, STATE_SIZE))
    sp = rng.normal(0.0, 10.0, (n, SETPOINT_SIZE))
    specials = [np.nan, np.inf, -np.inf]
    for b in range(0, n, 7):  # a bad number somewhere in the state or the setpoint
        row = st if b % 2 else sp
        row[b, rng.integers(row.shape[1])] = specials[b % 3]
    for b, (sl, limit) in zip(range(3, n, 5), [(SL_X, POSITION_LIMIT_M), (SL_V, SPEED_LIMIT_MPS),
                                               (SL_OMEGA, RATE_LIMIT_RADPS)] * n, strict=False):  # fmt: skip
        k = sl.start + int(rng.integers(3))
        st[b, k] = float(rng.choice([1.0, -1.0])) * limit * float(rng.choice([1.0, 1.0 + 1e-12, 2.0, 1e10]))
    want = _good_numpy(st, sp)
    assert 0 < want.sum() < n  # both kinds present
    np.testing.assert_array_equal(_good(st, sp), want)
