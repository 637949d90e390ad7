"""--inbound: two fleets, one per inbound path (pymavlink per message / batched), PX4 and ArduCopter vehicles, fed the
same datagrams (valid setpoints of every type_mask family, NaN and out-of-range fields, wrong target ids, offset
and body frames, FORCE_SET, attitude targets, heartbeats, commands, several frames per datagram, MAVLink 1, damaged
datagrams) and stepped frame by frame: their arrays stay bit-identical and they send byte-identical datagrams; the
batched one really wrote setpoints in batches."""

from __future__ import annotations

import argparse
import math
import random
import socket
import time

from proc_helpers import PATIENCE
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import fleet_ports

from flycam_sitl.adapters.mavlink import batch_decode as bd
from flycam_sitl.adapters.mavlink.offboard import LIMITS, decode_position_target
from flycam_sitl.adapters.mavlink.offboard_batch import position_targets
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.cli import _fleet_config, add_arguments
from flycam_sitl.apps.sitl.config import InboundPath
from flycam_sitl.apps.sitl.process import cli_args

N = 12
FRAMES = 160
MASKS = [2496, 2496, 3576, 3527, 3064, 1991, 2503 & ~1024, 4088, 2496 | 512, 0xFFF]  # pos+vel+yaw, pos, vel, ...
SPECIAL = [math.nan, math.inf, -math.inf, 1e5, -60.0]


class _Side:
    """One fleet, its client socket (the API links' remote port) and everything the fleet sent there."""

    def __init__(self, inbound: InboundPath) -> None:
        ports = fleet_ports(N) | {"gcs_port": 0}
        self.cfg = FleetConfig(vehicles=N, **ports, seed=3, autopilot=("px4", "ardupilot"), inbound=inbound, speed=4.0)
        self.socks = [self._bind(self.cfg.address(i).api_port) for i in range(N)]  # where vehicle i's API link sends
        self.fleet = Fleet(self.cfg)
        self.fleet.unix_start = 1.7e9
        self.got: list[list[bytes]] = [[] for _ in range(N)]
        self.sent = 0

    @staticmethod
    def _bind(port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        s.bind(("127.0.0.1", port))
        return s

    def send(self, i: int, data: bytes) -> None:
        self.socks[i].sendto(data, ("127.0.0.1", self.cfg.address(i).api_local))
        self.sent += 1

    def deliver(self) -> None:
        """Poll until every datagram sent so far was read (a few datagrams per poll: batches of varied size)."""
        deadline = time.monotonic() + PATIENCE * 10.0
        while sum(link.stats.datagrams_in for links in self.fleet.links for link in links) < self.sent:
            assert time.monotonic() < deadline, "datagrams lost on loopback"
            self.fleet._poll(0.001)

    def drain(self) -> None:
        for i, s in enumerate(self.socks):
            s.setblocking(False)
            while True:
                try:
                    self.got[i].append(s.recv(65535))
                except BlockingIOError:
                    break

    def close(self) -> None:
        self.fleet.close()
        for s in self.socks:
            s.close()


def _value(rng: random.Random, scale: float) -> float:
    return rng.choice(SPECIAL) if rng.random() < 0.04 else rng.uniform(-scale, scale)


def _setpoint(rng: random.Random, sysid: int) -> mavlink.MAVLink_message:
    target = sysid if rng.random() > 0.05 else rng.choice([0, sysid + 1])
    comp = 1 if rng.random() > 0.05 else rng.choice([0, 7])
    frame = 1 if rng.random() > 0.08 else rng.choice([7, 8, 9, 6])
    x = [_value(rng, 5.0), _value(rng, 5.0), -abs(_value(rng, 3.0)) - 1.0]
    v = [_value(rng, 1.0) for _ in range(3)]
    a = [_value(rng, 0.5) for _ in range(3)]
    return mavlink.MAVLink_set_position_target_local_ned_message(
        0, target, comp, frame, rng.choice(MASKS), *x, *v, *a, _value(rng, 3.0), _value(rng, 0.5))  # fmt: skip


def _traffic(rng: random.Random, frame: int, i: int, sysid: int, mav: mavlink.MAVLink, px4: bool) -> list[bytes]:
    """What the client sends vehicle i in this frame (the same for both fleets: same seed)."""
    out: list[bytes] = []
    if frame == 5:  # offboard (PX4) / guided (ArduCopter), arm; ArduCopter takes off
        mode = (1, 6, 0) if px4 else (1, 4, 0)
        out.append(mavlink.MAVLink_command_long_message(sysid, 1, 176, 0, *mode, 0, 0, 0, 0).pack(mav))
        out.append(mavlink.MAVLink_command_long_message(sysid, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0).pack(mav))
    if frame == 8 and not px4:
        out.append(mavlink.MAVLink_command_long_message(sysid, 1, 22, 0, 0, 0, 0, 0, 0, 0, 3.0).pack(mav))
    if frame % 25 == 0:
        out.append(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav))
    n = rng.choice([0, 1, 1, 1, 1, 1, 2, 3])
    frames = [_setpoint(rng, sysid).pack(mav, force_mavlink1=rng.random() < 0.1) for _ in range(n)]
    if rng.random() < 0.1:
        frames.append(mavlink.MAVLink_set_attitude_target_message(
            0, sysid, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, rng.uniform(0.3, 0.7)).pack(mav))  # fmt: skip
    if frames and rng.random() < 0.3:
        out.append(b"".join(frames))  # several frames in one datagram
    else:
        out.extend(frames)
    if rng.random() < 0.05 and out:
        bad = bytearray(out[-1])
        bad[rng.randrange(len(bad))] ^= 0x10  # a damaged datagram
        out[-1] = bytes(bad)
    return out


def _raise() -> bool:
    raise RuntimeError("personality bug")


def _arrays(f: Fleet) -> list[bytes]:
    a = f.arrays
    return [x.tobytes() for x in (a.state.data, a.setpoint.data, a.envelope.command.data, a.envelope.extrapolate,
                                  a.yaw_ref, a.yaw_rate, a.yaw_rate_active, a.ramp_active)]  # fmt: skip


def test_batched_and_pymavlink_inbound_paths_give_identical_fleets() -> None:
    a, b = _Side(InboundPath.PYMAVLINK), _Side(InboundPath.BATCHED)
    try:
        mavs = [mavlink.MAVLink(None, srcSystem=245, srcComponent=190) for _ in range(N)]
        rng = random.Random(5)
        offline = 0  # frames vehicle 4 spent rebooting
        for frame in range(FRAMES):
            if frame == 100:  # a personality bug in vehicle 2: isolated on either path, the others fly on
                for side in (a, b):
                    side.fleet.vehicles[2].personality.accepts_setpoints = _raise  # type: ignore[method-assign]
            if frame == 40:  # vehicle 4 reboots: its setpoints meanwhile are not flown (Vehicle.offline)
                for side in (a, b):
                    side.fleet.vehicles[4].reboot()
            offline += 4 in b.fleet.rebooting
            for i in range(N):
                px4 = a.fleet.vehicles[i].personality.name == "px4"
                for data in _traffic(rng, frame, i, a.cfg.address(i).sysid, mavs[i], px4):
                    a.send(i, data)
                    b.send(i, data)
            for side in (a, b):
                side.deliver()
                side.fleet.step_frame()  # the batched fleet applies what it read first
                side.drain()
            assert _arrays(a.fleet) == _arrays(b.fleet), f"frame {frame}: the arrays differ"
        assert a.fleet.isolation.isolated == b.fleet.isolation.isolated == [2]
        assert offline > 10, f"vehicle 4 was rebooting in {offline} frames"
        for va, vb in zip(a.fleet.vehicles, b.fleet.vehicles, strict=True):
            assert (va.counts, va.mode, va.armed) == (vb.counts, vb.mode, vb.armed)
            assert va.offboard.last_target == vb.offboard.last_target
        for i in range(N):
            assert a.got[i] and a.got[i] == b.got[i], f"vehicle {i}: the datagrams sent differ"
        px4 = [v for v in b.fleet.vehicles if v.personality.name == "px4" and v.index != 2]
        assert all(v.armed and v.mode.name == "OFFBOARD" for v in px4)  # the setpoints were flown, not ignored
        assert sum(v.counts["bad_setpoint"] for v in px4) > 10 and sum(v.counts["ignored_target"] for v in px4) > 5
        assert b.fleet.inbound.batched_rows > 100  # rounds of >= MIN_BATCH setpoints; smaller ones via the router
        assert a.fleet.inbound.batched_rows == 0
        stats = [(link.stats.frames_in, link.stats.bad_frames) for f in (a, b) for link in f.fleet.links[0]]
        assert stats[0] == stats[1] and stats[0][1] > 0
    finally:
        a.close()
        b.close()


def test_column_validation_equals_the_per_message_decoder() -> None:
    rng = random.Random(9)
    mav = mavlink.MAVLink(None)
    msgs = [_setpoint(rng, 1) for _ in range(4000)]
    data = [m.pack(mav) for m in msgs]
    frames = [bd.split_frames(d) for d in data]
    assert all(f is not None for f in frames)
    rows = bd.unpack(bd.SET_POSITION_TARGET, [bd.payload_of(d, f[0]) for d, f in zip(data, frames, strict=True)])
    ok, targets = position_targets(rows)
    pose = lambda: ((1.0, 2.0, -3.0), 0.5)  # noqa: E731
    r = 0
    for j, m in enumerate(mav.parse_buffer(b"".join(data)) or []):
        try:
            want = decode_position_target(m, pose, LIMITS) if m.coordinate_frame == 1 else None
        except ValueError:
            want = None
        assert bool(ok[j]) == (want is not None), (j, m)
        if want is not None:
            assert targets.target(r) == want
            r += 1
    assert 1200 < int(ok.sum()) < 3900


def test_the_cli_and_the_worker_processes_take_the_switch() -> None:
    assert FleetConfig().inbound is InboundPath.BATCHED
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    for value, path in (("pymavlink", InboundPath.PYMAVLINK), ("Batched", InboundPath.BATCHED)):
        cfg = _fleet_config(parser.parse_args(["--inbound", value]), None)
        assert cfg.inbound is path
        line = cli_args(cfg)
        assert line[line.index("--inbound") + 1] == path.value
