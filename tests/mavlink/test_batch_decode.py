"""adapters/mavlink/batch_decode.py against pymavlink: random field values (NaN, inf, zeros that truncate the
payload), MAVLink 1 and 2 frames, several frames per datagram, and damaged datagrams: the batched decoder accepts
exactly the datagrams whose every frame pymavlink accepts (of the hot kinds), and decodes the same values."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest
from link_helpers import pymavlink_decode, same_values
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import batch_decode as bd

SPECIAL = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e-45, 3.4e38, -1.0]


def _f(rng: random.Random) -> float:
    """A float32-exact value, often special or zero (zeros at the end truncate MAVLink 2 payloads)."""
    u = rng.random()
    if u < 0.3:
        return 0.0
    if u < 0.5:
        return rng.choice(SPECIAL)
    return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e4, 1e4)))[0]  # type: ignore[no-any-return]


def _message(rng: random.Random) -> mavlink.MAVLink_message:
    kind = rng.randrange(3)
    if kind == 0:
        return mavlink.MAVLink_set_position_target_local_ned_message(
            rng.randrange(2**32), rng.randrange(256), rng.choice([0, 0, 1, 5]), rng.choice([1, 7, 8, 9, 0]),
            rng.choice([0, 2496, 3576, 3527, 4095, rng.randrange(2**16)]), *(_f(rng) for _ in range(11)))  # fmt: skip
    if kind == 1:
        return mavlink.MAVLink_set_attitude_target_message(
            rng.randrange(2**32), rng.randrange(256), rng.randrange(256), rng.randrange(256),
            [_f(rng) for _ in range(4)], _f(rng), _f(rng), _f(rng), _f(rng))  # fmt: skip
    return mavlink.MAVLink_heartbeat_message(rng.randrange(256), rng.randrange(256), rng.randrange(256),
                                             rng.choice([0, rng.randrange(2**32)]), rng.randrange(256), 3)  # fmt: skip


def _datagram(rng: random.Random, mav: mavlink.MAVLink) -> tuple[bytes, bool]:
    """A datagram of 1-4 frames (v1 or v2) and whether it was damaged on purpose."""
    frames = [_message(rng).pack(mav, force_mavlink1=rng.random() < 0.25) for _ in range(rng.randint(1, 4))]
    data = bytearray(b"".join(frames))
    damage = rng.random() < 0.4
    if damage:
        how = rng.randrange(6)
        if how == 0:  # one flipped bit (header, payload or CRC)
            k = rng.randrange(len(data))
            data[k] ^= 1 << rng.randrange(8)
        elif how == 1:  # cut short
            del data[rng.randrange(1, len(data)) :]
        elif how == 2:  # junk before, between or after
            k = rng.randrange(len(data) + 1)
            data[k:k] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 3)))
        elif how == 3:  # a wrong length byte
            data[1] = rng.randrange(256)
        elif how == 4:  # another message kind in the datagram
            data += mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
        else:  # a signed (or unknown-flag) frame
            if data[0] == mavlink.PROTOCOL_MARKER_V2:
                data[2] = rng.choice([1, 2])
    return bytes(data), damage


def test_batched_decoder_equals_pymavlink_on_random_datagrams() -> None:
    rng = random.Random(12)
    mav = mavlink.MAVLink(None, srcSystem=17, srcComponent=190)
    accepted = refused = damaged_accepted = 0
    by_kind: dict[int, list[tuple[bytes, bd.Frame]]] = {}
    for _ in range(3000):
        mav.seq = rng.randrange(256)
        data, damaged = _datagram(rng, mav)
        ref = pymavlink_decode(data)
        good = [m for m in ref if m.get_type() not in ("BAD_DATA", "UNKNOWN")]
        hot = all(m.get_msgId() in bd.FAST_IDS for m in good)
        whole = len(good) == len(ref) and sum(len(m.get_msgbuf()) for m in good) == len(data)
        unsigned = all(m.get_header().incompat_flags == 0 for m in good)
        frames = bd.split_frames(data)
        if frames is None:
            refused += 1
            assert not (good and hot and whole and unsigned), data.hex()
            continue
        accepted += 1
        damaged_accepted += damaged  # a flipped bit inside a field that pymavlink accepts too (no CRC failure)
        assert hot and whole and unsigned and len(frames) == len(good), data.hex()
        for f, m in zip(frames, good, strict=True):
            assert f.msg_id == m.get_msgId()
            assert bytes(m.get_msgbuf()) == data[f.start : f.end]
            by_kind.setdefault(f.msg_id, []).append((data, f))
            row = bd.unpack(f.msg_id, [bd.payload_of(data, f)]).tolist()[0]
            built = bd.message(data, f, row)
            for name in m.get_fieldnames():
                mine, ref = getattr(built, name), getattr(m, name)
                assert same_values(mine, ref), (name, mine, ref)
            assert (built.get_srcSystem(), built.get_srcComponent(), built.get_seq()) == \
                (m.get_srcSystem(), m.get_srcComponent(), m.get_seq())
            assert built.get_msgbuf() == m.get_msgbuf() and built.get_payload() == m.get_payload()
            assert built.get_crc() == m.get_crc() and built.get_type() == m.get_type()
    assert accepted > 1000 and refused > 800 and damaged_accepted < accepted // 10
    # many frames of a kind at once: the same columns as one at a time
    for mid, items in by_kind.items():
        rows = bd.unpack(mid, [bd.payload_of(d, f) for d, f in items])
        one = np.concatenate([bd.unpack(mid, [bd.payload_of(d, f)]) for d, f in items])
        assert rows.tobytes() == one.tobytes() and len(rows) == len(items) > 100


@pytest.mark.parametrize("keep", [0, 1, 20, 53, 60])
def test_truncated_and_overlong_payloads_zero_extend_or_cut_aspymavlink_decode(keep: int) -> None:
    mav = mavlink.MAVLink(None, srcSystem=3)
    m = mavlink.MAVLink_set_position_target_local_ned_message(1, 2, 1, 1, 2496, *([1.5] * 11))
    full = bytes(m.pack(mav, force_mavlink1=True))[6:-2]  # the untruncated payload
    body = (full + b"\x07" * 7)[:keep]
    head = bytes([0xFD, len(body), 0, 0, 9, 3, 1, 84, 0, 0])
    crc = mavlink.x25crc(head[1:] + body)
    crc.accumulate(bytes([m.crc_extra]))
    data = head + body + struct.pack("<H", crc.crc)
    ref = pymavlink_decode(data)
    frames = bd.split_frames(data)
    assert frames is not None and len(ref) == 1 and ref[0].get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    row = bd.unpack(84, [bd.payload_of(data, frames[0])]).tolist()[0]
    built = bd.message(data, frames[0], row)
    assert all(same_values(getattr(built, n), getattr(ref[0], n)) for n in ref[0].get_fieldnames())
    assert built.x == (1.5 if keep >= 8 else 0.0)


def test_signed_frames_and_other_kinds_go_topymavlink_decode() -> None:
    mav = mavlink.MAVLink(None, srcSystem=3)
    mav.signing.secret_key = bytes(32)
    mav.signing.sign_outgoing = True
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    assert bd.split_frames(hb.pack(mav)) is None  # signed
    plain = mavlink.MAVLink(None, srcSystem=3)
    assert bd.split_frames(hb.pack(plain)) is not None
    cmd = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(plain)
    assert bd.split_frames(cmd) is None and bd.split_frames(hb.pack(plain) + cmd) is None
    assert bd.split_frames(b"") is None and bd.split_frames(b"\xfd") is None
