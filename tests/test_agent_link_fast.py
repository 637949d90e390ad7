"""The agent link's fast path (adapters/mavlink/client/fast_rx.py) against pymavlink: random hot telemetry (MAVLink 1
and 2, truncated payloads, several frames per datagram) and damaged or mixed datagrams decode to the same messages,
and a VehicleLink reading a stream through it ends in exactly the state of one reading it through pymavlink alone;
Telemetry.R is bit for bit core.so3.quat_to_R."""

from __future__ import annotations

import math
import random
import socket
import struct

import numpy as np
from link_helpers import pymavlink_decode, same_values
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client import fast_rx
from flycam_sitl.adapters.mavlink.client.link import Telemetry, VehicleLink
from flycam_sitl.core.so3 import quat_to_R

SPECIAL = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e-45, 3.4e38, -1.0]


def _f(rng: random.Random) -> float:
    u = rng.random()
    if u < 0.3:
        return 0.0
    if u < 0.45:
        return rng.choice(SPECIAL)
    return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e4, 1e4)))[0]  # type: ignore[no-any-return]


def _hot(rng: random.Random) -> mavlink.MAVLink_message:
    kind = rng.randrange(5)
    if kind == 0:
        return mavlink.MAVLink_local_position_ned_message(rng.randrange(2**32), *(_f(rng) for _ in range(6)))
    if kind == 1:
        return mavlink.MAVLink_attitude_quaternion_message(
            rng.randrange(2**32), *(_f(rng) for _ in range(7)), [_f(rng) for _ in range(4)])  # fmt: skip
    if kind == 2:
        return mavlink.MAVLink_highres_imu_message(
            rng.randrange(2**64), *(_f(rng) for _ in range(13)), rng.randrange(2**16), rng.randrange(256))  # fmt: skip
    if kind == 3:
        return mavlink.MAVLink_extended_sys_state_message(rng.randrange(5), rng.randrange(5))
    mode = rng.choice([0, 6 << 16, rng.randrange(2**32)])
    return mavlink.MAVLink_heartbeat_message(rng.randrange(256), rng.randrange(256), rng.randrange(256), mode,
                                             rng.randrange(256), 3)  # fmt: skip


def _datagram(rng: random.Random, mav: mavlink.MAVLink) -> bytes:
    data = bytearray(b"".join(_hot(rng).pack(mav, force_mavlink1=rng.random() < 0.2)
                              for _ in range(rng.randint(1, 4))))  # fmt: skip
    if rng.random() < 0.4:
        how = rng.randrange(5)
        if how == 0:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        elif how == 1:
            del data[rng.randrange(1, len(data)) :]
        elif how == 2:
            k = rng.randrange(len(data) + 1)
            data[k:k] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 3)))
        elif how == 3:
            data += mavlink.MAVLink_command_ack_message(400, rng.randrange(6)).pack(mav)
        elif data[0] == mavlink.PROTOCOL_MARKER_V2:
            data[2] = 1  # signed
    return bytes(data)


def test_fast_decode_equals_pymavlink_or_leaves_the_datagram_to_it() -> None:
    rng = random.Random(7)
    mav = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    accepted = refused = 0
    for _ in range(3000):
        mav.seq = rng.randrange(256)
        data = _datagram(rng, mav)
        ref = pymavlink_decode(data)
        good = [m for m in ref if m.get_type() not in ("BAD_DATA", "UNKNOWN")]
        whole = len(good) == len(ref) and sum(len(m.get_msgbuf()) for m in good) == len(data)
        hot = all(m.get_msgId() in fast_rx.HOT_IDS and m.get_header().incompat_flags == 0 for m in good)
        got = fast_rx.decode(data)
        if got is None:
            refused += 1
            assert not (good and whole and hot), data.hex()
            continue
        accepted += 1
        assert whole and hot and len(got) == len(good)
        for m, g in zip(good, got, strict=True):
            assert (g.get_type(), g.get_msgId(), g.get_srcSystem(), g.get_srcComponent()) == \
                (m.get_type(), m.get_msgId(), m.get_srcSystem(), m.get_srcComponent())  # fmt: skip
            for name in m.get_fieldnames():
                assert same_values(getattr(g, name), getattr(m, name)), (m.get_type(), name)
    assert accepted > 1000 and refused > 500


def _link_pair() -> tuple[VehicleLink, VehicleLink, socket.socket]:
    """Two agent links (udpin) fed the same datagrams by one socket; the second one reads through pymavlink only."""
    links = [VehicleLink("udpin:127.0.0.1:0", sysid=42) for _ in range(2)]
    links[1]._udp = fast_rx.UdpReader(None)  # never usable: every datagram through recv_match
    return links[0], links[1], socket.socket(socket.AF_INET, socket.SOCK_DGRAM)


def test_a_link_through_the_fast_path_ends_where_pymavlink_alone_ends() -> None:
    rng = random.Random(3)
    fast, slow, tx = _link_pair()
    vehicle, other = mavlink.MAVLink(None, srcSystem=42, srcComponent=1), mavlink.MAVLink(None, srcSystem=9)
    try:
        ports = [ln.conn.port.getsockname()[1] for ln in (fast, slow)]
        stream = [mavlink.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3).pack(vehicle)]
        for k in range(400):
            u = rng.random()
            if u < 0.7:
                data = b"".join(m.pack(vehicle) for m in (
                    mavlink.MAVLink_local_position_ned_message(1000 + 40 * k, *(rng.uniform(-9, 9) for _ in range(6))),
                    mavlink.MAVLink_attitude_quaternion_message(1000 + 40 * k, 0.9, 0.1, -0.2, 0.3, 0.01, 0.0, 0.2),
                    mavlink.MAVLink_highres_imu_message((1000 + 40 * k) * 1000 + 137, *([0.5] * 13), 0, 0),
                ))  # fmt: skip
            elif u < 0.8:
                data = _datagram(rng, vehicle)  # damaged or mixed: pymavlink's
            elif u < 0.9:
                data = mavlink.MAVLink_command_ack_message(400, rng.randrange(5)).pack(vehicle)
            else:
                data = _hot(rng).pack(other)  # another vehicle's: ignored by both
            stream.append(bytes(data))
        for data in stream:
            for p in ports:
                tx.sendto(data, ("127.0.0.1", p))
            for ln in (fast, slow):
                ln.poll(0.5)
        for ln in (fast, slow):  # whatever pymavlink still holds
            while ln.poll(0.05):
                pass
        a, b = fast.tm, slow.tm
        assert fast.sysid == slow.sysid == 42
        # (not ``t``: the random frames' time stamps jump back and forth, and the time continued across those
        # "reboots" depends on the wall time each link read them at)
        for name in ("t_ms", "t_boot", "armed", "custom_mode", "autopilot", "landed_state", "have_position"):
            assert same_values(getattr(a, name), getattr(b, name)), name
        for name in ("x", "v", "q", "omega"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert fast.acks == slow.acks and fast.bad == slow.bad
        assert a.have_position and a.landed_state is not None
        # the fast link left most datagrams to fast_rx: pymavlink parsed fewer of them
        assert fast.conn.mav.total_packets_received < slow.conn.mav.total_packets_received // 2
        assert fast.conn.clients == slow.conn.clients  # replies go to the same peer
    finally:
        for ln in (fast, slow):
            ln.close()
        tx.close()


def test_a_mixed_datagram_is_parsed_whole_and_the_next_ones_stay_on_the_fast_path() -> None:
    """A datagram with a kind fast_rx leaves to pymavlink (SYSTEM_TIME beside the hot telemetry, as the SITL sends
    its 1 Hz stream in a frame's datagram) goes to pymavlink whole: the hot datagrams queued behind it are still read
    by fast_rx (pymavlink parses one message per datagram it reads and would keep the rest, and then every datagram
    behind them, to itself), and the link ends where pymavlink alone ends."""
    fast, slow, tx = _link_pair()
    vehicle = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    try:
        ports = [ln.conn.port.getsockname()[1] for ln in (fast, slow)]

        def hot(k: int) -> bytes:
            return b"".join(m.pack(vehicle) for m in (
                mavlink.MAVLink_local_position_ned_message(1000 + 40 * k, 0.1 * k, -0.2 * k, -5.0, 1.0, 2.0, 0.0),
                mavlink.MAVLink_attitude_quaternion_message(1000 + 40 * k, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                mavlink.MAVLink_highres_imu_message((1000 + 40 * k) * 1000 + 137, *([0.5] * 13), 0, 0),
            ))  # fmt: skip

        first = mavlink.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3).pack(vehicle)
        mixed = hot(1) + mavlink.MAVLink_system_time_message(1_798_000_000_000_000, 1040).pack(vehicle)
        for p in ports:
            tx.sendto(first, ("127.0.0.1", p))
        for ln in (fast, slow):
            assert ln.poll(0.5) == 1  # pymavlink's protocol detection: its first datagram
        parsed = fast.conn.mav.total_packets_received
        for data in (mixed, *(hot(k) for k in range(2, 8))):
            for p in ports:
                tx.sendto(data, ("127.0.0.1", p))
        for ln in (fast, slow):
            n = 0
            while n < 4 + 6 * 3:
                got = ln.poll(0.5)
                assert got, f"the link read {n} of the 22 messages sent"
                n += got
        assert fast.conn.mav.buf_len() == 0
        assert fast.conn.mav.total_packets_received - parsed == 4  # the mixed datagram only
        for name in ("t_ms", "t_boot", "have_position"):
            assert same_values(getattr(fast.tm, name), getattr(slow.tm, name)), name
        for name in ("x", "v", "q"):
            np.testing.assert_array_equal(getattr(fast.tm, name), getattr(slow.tm, name), err_msg=name)
        np.testing.assert_allclose(fast.tm.x, [0.7, -1.4, -5.0], atol=1e-6)
    finally:
        for ln in (fast, slow):
            ln.close()
        tx.close()


def test_telemetry_rotation_is_bit_for_bit_quat_to_r() -> None:
    rng = np.random.default_rng(5)
    tm = Telemetry()
    for _ in range(5000):
        tm.q = rng.normal(0, 1, 4) * rng.uniform(0.5, 1.5)
        np.testing.assert_array_equal(tm.R, quat_to_R(tm.q))
