"""batch_udp.scan_frames / drain_scan read ATTITUDE.time_boot_ms and HEARTBEAT's modes as pymavlink decodes them."""

from __future__ import annotations

import random
import socket

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_udp import (
    _ATTITUDE_EXTRA,
    _HEARTBEAT_EXTRA,
    drain_scan,
    scan_frames,
    scratch_buffer,
)


def _arrays(n: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return (np.full(n, -1, np.int64), np.zeros(n, np.int64), np.full(n, -1, np.int64), np.full(n, -1, np.int64))


def _random_frames(rng: random.Random, mav: mavlink.MAVLink, k: int, v1: bool) -> list[bytes]:
    out = []
    for _ in range(k):
        r = rng.random()
        if r < 0.35:  # time_boot_ms 0 and small values: MAVLink 2 cuts the payload's trailing zeros
            t = rng.choice([0, 1, 255, 65536, rng.randrange(2**32)])
            msg: mavlink.MAVLink_message = mavlink.MAVLink_attitude_message(t, *(rng.choice([0.0, rng.uniform(-1, 1)])
                                                                               for _ in range(6)))  # fmt: skip
        elif r < 0.6:
            msg = mavlink.MAVLink_heartbeat_message(2, 12, rng.choice([0, 1, 129, 157]),
                                                    rng.choice([0, 0x60000, 0x40000, rng.randrange(2**32)]),
                                                    rng.choice([0, 3, 4]), rng.choice([0, 3]))  # fmt: skip
        elif r < 0.8:
            msg = mavlink.MAVLink_local_position_ned_message(rng.randrange(2**32), 1.0, 2.0, -5.0, 0.0, 0.0, 0.0)
        else:
            msg = mavlink.MAVLink_system_time_message(rng.randrange(2**60), rng.randrange(2**32))
        out.append(msg.pack(mav, force_mavlink1=v1))
        mav.seq = (mav.seq + 1) & 0xFF
    return out


def _pymavlink_view(data: bytes) -> tuple[int, int, int, int, int]:
    """(frames, last ATTITUDE time_boot_ms, attitudes, last custom_mode, last base_mode) as pymavlink decodes."""
    dec = mavlink.MAVLink(None)
    dec.robust_parsing = True
    t, count, mode, base, frames = -1, 0, -1, -1, 0
    for m in dec.parse_buffer(data) or []:
        if isinstance(m, mavlink.MAVLink_bad_data):
            continue
        frames += 1
        if m.get_type() == "ATTITUDE":
            t, count = m.time_boot_ms, count + 1
        elif m.get_type() == "HEARTBEAT":
            mode, base = m.custom_mode, m.base_mode
    return frames, t, count, mode, base


def test_crc_extras_are_pymavlinks() -> None:
    assert _ATTITUDE_EXTRA == mavlink.MAVLink_attitude_message.crc_extra
    assert _HEARTBEAT_EXTRA == mavlink.MAVLink_heartbeat_message.crc_extra


def test_scan_agrees_with_pymavlink_on_random_datagrams() -> None:
    rng = random.Random(7)
    for trial in range(300):
        mav = mavlink.MAVLink(None, srcSystem=rng.randrange(1, 255), srcComponent=1)
        if trial % 4 == 1:  # signed frames: the signature follows the CRC
            mav.signing.secret_key = bytes(range(32))
            mav.signing.link_id = 1
            mav.signing.sign_outgoing = True
        data = b"".join(_random_frames(rng, mav, rng.randrange(1, 12), v1=trial % 4 == 0))  # MAVLink 1 frames too
        buf = np.frombuffer(data, np.uint8).copy()
        t, att, mode, base = _arrays()
        frames = scan_frames(buf, len(data), 0, t, att, mode, base)
        assert (frames, int(t[0]), int(att[0]), int(mode[0]), int(base[0])) == _pymavlink_view(data), trial


def test_a_corrupted_frame_is_not_read() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = mavlink.MAVLink_attitude_message(1234, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav)
    bad = bytearray(mavlink.MAVLink_attitude_message(9999, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav))
    bad[12] ^= 0x40  # a payload byte: the CRC no longer matches
    hb = bytearray(mavlink.MAVLink_heartbeat_message(2, 12, 157, 0x60000, 4, 3).pack(mav))
    hb[-1] ^= 0x01  # the CRC itself
    data = good + bytes(bad) + bytes(hb)
    t, att, mode, base = _arrays()
    assert scan_frames(np.frombuffer(data, np.uint8).copy(), len(data), 0, t, att, mode, base) == 3
    assert (int(t[0]), int(att[0]), int(mode[0]), int(base[0])) == (1234, 1, -1, -1)
    assert _pymavlink_view(data)[1:] == (1234, 1, -1, -1)


def test_drain_scan_reads_each_socket_for_its_vehicle() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for s in rx:
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        for k, s in enumerate(rx[:2]):
            for t in (100 * k + 1, 100 * k + 2):
                frames = (mavlink.MAVLink_heartbeat_message(2, 12, 157 - k, 0x60000 + k, 4, 3).pack(mav)
                          + mavlink.MAVLink_attitude_message(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav))  # fmt: skip
                tx.sendto(frames, s.getsockname())
        fds = np.array([s.fileno() for s in rx], np.int32)
        t, att, mode, base = _arrays(5)
        got = (0, 0)
        for _ in range(200):  # loopback delivery is immediate; a few tries on a loaded machine
            d, f = drain_scan(fds, np.array([4, 2, 0], np.int64), scratch_buffer(), t, att, mode, base)
            got = (got[0] + d, got[1] + f)
            if got[0] == 4:
                break
        assert got == (4, 8)
        assert t.tolist() == [-1, -1, 102, -1, 2] and att.tolist() == [0, 0, 2, 0, 2]
        assert mode.tolist() == [-1, -1, 0x60001, -1, 0x60000] and base.tolist() == [-1, -1, 156, -1, 157]
    finally:
        for s in (*rx, tx):
            s.close()
