"""batch_split.split_datagrams against batch_decode.split_frames, datagram by datagram: valid hot frames (MAVLink 2
and 1, truncated payloads, several back to back), other kinds, signed frames, corrupted and cut bytes, junk."""

from __future__ import annotations

import random

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_decode import split_frames
from flycam_sitl.adapters.mavlink.batch_split import split_datagrams


def _mav(seq: int, v1: bool = False, signed: bool = False) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    mav.seq = seq
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 1
        mav.signing.timestamp = 1000
    return mav


def _frames(rng: random.Random) -> list[bytes]:
    """One frame each of the hot kinds and a few others, in both protocol versions."""
    out = []
    for k in range(6):
        v1 = k % 3 == 2
        mav = _mav(rng.randrange(256), v1=v1, signed=k == 5)
        x = rng.choice([0.0, rng.uniform(-50, 50)])  # zeros: MAVLink 2 truncates trailing zero bytes
        out.append(mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 1, 2496, x, -x, -5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav))  # fmt: skip
        out.append(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(_mav(rng.randrange(256), v1=v1)))
        out.append(mavlink.MAVLink_set_attitude_target_message(
            0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, x, 0.5).pack(_mav(rng.randrange(256), v1=v1)))  # fmt: skip
        out.append(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(_mav(0, v1=v1)))
    return out


def _datagram(rng: random.Random, frames: list[bytes]) -> bytes:
    data = b"".join(rng.choice(frames) for _ in range(rng.choice([1, 1, 1, 2, 3])))
    how = rng.randrange(8)
    if how == 0 and data:  # a flipped bit
        i = rng.randrange(len(data))
        data = data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1 :]
    elif how == 1:  # cut
        data = data[: rng.randrange(len(data) + 1)]
    elif how == 2:  # trailing junk
        data += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 4)))
    elif how == 3:  # junk
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
    return data


def test_split_datagrams_equals_split_frames() -> None:
    rng = random.Random(7)
    frames = _frames(rng)
    datagrams = [_datagram(rng, frames) for _ in range(3000)]
    start = np.cumsum([0] + [len(d) for d in datagrams[:-1]]).astype(np.int64)
    length = np.array([len(d) for d in datagrams], np.int64)
    buf = np.frombuffer(b"".join(datagrams) + b"\x00", np.uint8)  # a trailing byte: no datagram reads past its end
    got = split_datagrams(buf, start, length)
    want = [split_frames(d) for d in datagrams]
    assert got == want
    kinds = {len(w) if w else 0 for w in want}
    assert {0, 1, 2, 3} <= kinds  # every case was met: not hot, one, two and three hot frames
    assert sum(w is None for w in want) > 500 and sum(w is not None for w in want) > 500


def test_empty_poll() -> None:
    assert split_datagrams(np.zeros(4, np.uint8), np.zeros(0, np.int64), np.zeros(0, np.int64)) == []
    assert split_datagrams(np.zeros(4, np.uint8), np.zeros(1, np.int64), np.zeros(1, np.int64)) == [None]
