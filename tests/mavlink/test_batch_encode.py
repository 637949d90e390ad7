"""The batched MAVLink 2 encoder (adapters/mavlink/batch_encode.py) against pymavlink, byte for byte.

For every message kind the SITL streams (telemetry.STREAMS), random field values with zeros (payload truncation),
type extremes, NaN/inf floats and negative ints, unsigned and signed: each batched frame equals pymavlink's own
``msg.pack(mav)`` with the same seq/sysid/compid (and key, link id, timestamp), and pymavlink's parser decodes it to
the values given.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import batch_encode as be
from flycam_sitl.adapters.mavlink.telemetry import STREAMS

KEY = bytes(range(7, 39))
CLASSES = [mavlink.mavlink_map.get(mid) or apm.mavlink_map[mid] for mid, _, _ in STREAMS]
FLOAT_SPECIALS = [math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 3.4028234663852886e38, -1e38, 1e-45, 1e-300]


def _ints(ctype: str, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    _, (lo, hi) = be.C_TYPES[ctype]
    dtype = np.uint64 if ctype == "uint64_t" else np.int64
    a = rng.integers(lo, hi, size=shape, dtype=dtype, endpoint=True)
    pick = rng.random(shape)
    a[pick < 0.1] = lo
    a[(pick >= 0.1) & (pick < 0.2)] = hi
    a[(pick >= 0.2) & (pick < 0.35)] = 0
    if lo < 0:
        a[(pick >= 0.35) & (pick < 0.45)] = -1
    return a


def _floats(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(0.0, 1e3, size=shape) * 10.0 ** rng.integers(-6, 6, size=shape)
    pick = rng.random(shape)
    specials = rng.choice(np.array(FLOAT_SPECIALS), size=shape)
    a[pick < 0.4] = specials[pick < 0.4]
    return a


def random_columns(lay: be.Layout, b: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random values of every field, with rows whose trailing wire fields are zero (and row 0 all zero)."""
    cols: dict[str, np.ndarray] = {}
    for f in lay.fields:
        shape = (b,) if f.count == 1 else (b, f.count)
        cols[f.name] = _floats(shape, rng) if be.C_TYPES[f.ctype][1] is None else _ints(f.ctype, shape, rng)
    cut = rng.integers(0, len(lay.fields) + 1, size=b)  # row i: wire fields from cut[i] on are zero
    cut[0] = 0
    for j, f in enumerate(lay.fields):
        rows = cut <= j
        cols[f.name][rows] = 0
    return cols


def _python(value: np.ndarray) -> Any:
    return value.tolist()


def pymavlink_frames(cls: type, cols: dict[str, np.ndarray], seq: np.ndarray, sysid: np.ndarray,
                     compid: np.ndarray, signing: be.Signing | None) -> list[bytes]:
    out = []
    for i in range(len(seq)):
        mav = mavlink.MAVLink(None, srcSystem=int(sysid[i]), srcComponent=int(compid[i]))
        mav.seq = int(seq[i])
        if signing is not None:
            mav.signing.secret_key = signing.key
            mav.signing.sign_outgoing = True
            mav.signing.link_id = int(np.asarray(signing.link_id)[i])
            mav.signing.timestamp = int(np.asarray(signing.timestamp)[i])
        msg = cls(**{n: _python(c[i]) for n, c in cols.items()})
        out.append(msg.pack(mav))
    return out


def _same(decoded: Any, given: np.ndarray, ctype: str) -> bool:
    if be.C_TYPES[ctype][1] is not None:
        return bool(np.array_equal(np.asarray(decoded), given))
    want = given.astype(np.float32) if ctype == "float" else given
    return bool(np.array_equal(np.asarray(decoded, dtype=want.dtype), want, equal_nan=True))


def check_decodes(lay: be.Layout, frames: list[bytes], cols: dict[str, np.ndarray], signed: bool) -> None:
    for i, frame in enumerate(frames):
        parser = apm.MAVLink(None)  # the ardupilotmega dialect includes common
        if signed:
            parser.signing.secret_key = KEY
        msg = parser.decode(bytearray(frame))
        assert msg.get_msgId() == lay.msg_id
        assert msg.get_signed() == signed
        for f in lay.fields:
            assert _same(getattr(msg, f.name), cols[f.name][i], f.ctype), (lay.name, f.name, i)


@pytest.mark.parametrize("b", [1, 7, 1000])
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_every_stream_matches_pymavlink(b: int, signed: bool) -> None:
    rng = np.random.default_rng(1000 * b + signed)
    for cls in CLASSES:
        lay = be.layout(cls)
        cols = random_columns(lay, b, rng)
        seq = rng.integers(0, 256, size=b)
        sysid = rng.integers(1, 256, size=b)
        compid = rng.integers(0, 256, size=b)
        signing = None
        if signed:
            stamps = rng.integers(0, 2**48, size=b, dtype=np.uint64)
            stamps[0] = 2**48 - 1
            signing = be.Signing(KEY, rng.integers(0, 256, size=b), stamps)
        batch = be.encode(cls, cols, seq, sysid, compid, signing)
        want = pymavlink_frames(cls, cols, seq, sysid, compid, signing)
        got = batch.frames()
        assert len(got) == b
        mismatched = [i for i in range(b) if got[i] != want[i]]
        assert not mismatched, (lay.name, mismatched[:5], got[mismatched[0]].hex(), want[mismatched[0]].hex())
        assert b"".join(got) == batch.data == b"".join(bytes(v) for v in batch.views())
        check_decodes(lay, got if b < 1000 else got[:50], cols, signed)


def test_truncation_keeps_one_byte_and_streams_cover_periodic_set() -> None:
    names = {be.layout(c).name for c in CLASSES}
    assert {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HIGHRES_IMU", "ALTITUDE",
            "VFR_HUD", "GPS_RAW_INT", "SYS_STATUS", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "HEARTBEAT"} <= names
    cls = mavlink.MAVLink_attitude_message
    frame = be.encode(cls, {n: np.zeros(3) for n in cls.fieldnames}, [0, 1, 2], 1).frames()
    assert [len(f) for f in frame] == [13, 13, 13]  # 10 header + 1 payload byte + 2 CRC
    assert frame[2] == cls(0, 0, 0, 0, 0, 0, 0).pack(_mav(seq=2))


def _mav(seq: int = 0, sysid: int = 1) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    return mav


def test_input_forms_agree_and_defaults_apply() -> None:
    cls = mavlink.MAVLink_battery_status_message
    lay = be.layout(cls)
    rng = np.random.default_rng(3)
    cols = random_columns(lay, 5, rng)
    ref = be.encode(cls, cols, 7, 9).data
    small = {n: np.clip(c, -(2**31), 2**31 - 1) for n, c in cols.items()}  # float64 holds these exactly
    flat = np.concatenate([small[n].reshape(5, -1).astype(np.float64) for n in cls.fieldnames], axis=1)
    assert be.encode(cls, flat, 7, 9).data == be.encode(cls, small, 7, 9).data
    rec = np.zeros(5, dtype=lay.dtype)
    for n, c in cols.items():
        rec[n] = c
    assert be.encode(cls, rec, 7, 9).data == ref
    # extension fields missing: the constructor's defaults, as pymavlink
    base = {n: cols[n] for n in cls.fieldnames[:9]}
    got = be.encode(cls, base, 7, 9).frames()
    assert got[1] == cls(**{n: _python(c[1]) for n, c in base.items()}).pack(_mav(7, 9))


def test_float_columns_cast_together_keep_pymavlink_bytes_and_name_the_bad_field() -> None:
    """The float64 columns of float fields are cast and checked in one go: NaN, inf, float32 extremes and values
    that round to float32 pack as pymavlink packs them; one too large for a float is refused naming its field."""
    cls = mavlink.MAVLink_attitude_message
    f32max = float(np.finfo(np.float32).max)
    cols: dict[str, Any] = {
        "time_boot_ms": np.array([1, 2, 3], np.int64),
        "roll": np.array([math.nan, -math.inf, 0.1]),
        "pitch": np.array([math.inf, f32max, -f32max]),
        "yaw": np.array([1e-46, 1.0 + 2**-30, -0.0]),
        "rollspeed": 0.25,  # a scalar, broadcast
        "pitchspeed": np.array([1, 2, 3], np.int64),  # ints into a float field
        "yawspeed": np.array([3.0, 2.0, 1.0], np.float32),
    }
    got = be.encode(cls, cols, np.array([5, 6, 7]), 9).frames()
    for i, frame in enumerate(got):
        row = {n: _python(np.broadcast_to(c, (3,))[i]) for n, c in cols.items()}
        assert frame == cls(**row).pack(_mav(5 + i, 9))
    bad = {**cols, "yawspeed": np.array([1.0, 1e39, 1.0])}
    with pytest.raises(be.BatchEncodeError, match="yawspeed"):
        be.encode(cls, bad, 0, 1)
    # Python scalars (broadcast): ints into int and float fields, float32 extremes, NaN, inf
    scalars: dict[str, Any] = {"time_boot_ms": 2**32 - 1, "roll": f32max, "pitch": -math.inf, "yaw": math.nan,
                               "rollspeed": 7, "pitchspeed": 2**53 + 1, "yawspeed": -(2**40) - 3}  # fmt: skip
    frame = be.encode(cls, scalars, 3, 9).frames()[0]
    assert frame == cls(**scalars).pack(_mav(3, 9))


@pytest.mark.parametrize("as_column", [True, False], ids=["columns", "python-scalars"])
@pytest.mark.parametrize(
    ("field", "value"),
    [("time_boot_ms", -1), ("time_boot_ms", 2**32), ("time_boot_ms", 1.5), ("roll", 1e39), ("roll", -3.5e38),
     ("time_boot_ms", math.nan), ("time_boot_ms", 2**64)],
)  # fmt: skip
def test_values_pymavlink_refuses_are_refused(field: str, value: float, as_column: bool) -> None:
    """As one-row columns and as Python scalars (broadcast): refused naming the field, as pymavlink refuses them."""
    cls = mavlink.MAVLink_attitude_message
    fields: dict[str, Any] = dict.fromkeys(cls.fieldnames, 0)
    fields[field] = value
    with pytest.raises((struct.error, OverflowError)):
        cls(**fields).pack(_mav())
    given = {n: np.array([v]) for n, v in fields.items()} if as_column else fields
    with pytest.raises(be.BatchEncodeError, match=field):
        be.encode(cls, given, 0, 1)


def test_bad_shapes_and_missing_fields() -> None:
    cls = mavlink.MAVLink_attitude_message
    with pytest.raises(be.BatchEncodeError, match="yawspeed missing"):
        be.encode(cls, {n: [0.0] for n in cls.fieldnames[:-1]}, 0, 1)
    with pytest.raises(be.BatchEncodeError, match="no field"):
        be.encode(cls, {"speed": [1.0]}, 0, 1)
    with pytest.raises(be.BatchEncodeError, match=r"\(B, 7\)"):
        be.encode(cls, np.zeros((2, 6)), 0, 1)
    with pytest.raises(be.BatchEncodeError, match="different lengths"):
        be.encode(cls, {"roll": [1.0, 2.0], "pitch": [1.0]}, 0, 1)


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_encode_for_links_takes_and_advances_their_counters(signed: bool) -> None:
    """Rows for pymavlink link objects (one listed twice): the same bytes as packing one message at a time the way
    Link.queue does, and the links' seq / signing timestamps end where Link.queue leaves them."""
    cls = mavlink.MAVLink_global_position_int_message
    rng = np.random.default_rng(11)
    cols = random_columns(be.layout(cls), 4, rng)

    def links() -> list[mavlink.MAVLink]:
        out = []
        for i in range(3):
            mav = mavlink.MAVLink(None, srcSystem=10 + i, srcComponent=1)
            mav.seq = (254 + i) & 0xFF  # 254, 255, 0: wraps
            if signed:
                mav.signing.secret_key = KEY
                mav.signing.sign_outgoing = True
                mav.signing.link_id = i
                mav.signing.timestamp = 5_000 * (i + 1)
            out.append(mav)
        return out

    ours, theirs = links(), links()
    rows = [ours[0], ours[1], ours[2], ours[0]]
    got = be.encode_for(cls, cols, rows).frames()
    want = []
    for i, mav in enumerate([theirs[0], theirs[1], theirs[2], theirs[0]]):
        want.append(cls(**{n: _python(c[i]) for n, c in cols.items()}).pack(mav))
        mav.seq = (mav.seq + 1) & 0xFF
    assert got == want
    assert [m.seq for m in ours] == [m.seq for m in theirs] == [0, 0, 1]
    assert [m.signing.timestamp for m in ours] == [m.signing.timestamp for m in theirs]
    if signed:
        ours[1].signing.secret_key = bytes(32)
        with pytest.raises(be.BatchEncodeError, match="signing"):
            be.encode_for(cls, cols, rows)


def test_every_dialect_message_without_char_fields_matches_pymavlink() -> None:
    """Beyond the streams: every ardupilotmega (and so common) message this encoder supports, B = 7, signed."""
    rng = np.random.default_rng(5)
    supported = 0
    for cls in apm.mavlink_map.values():
        if "char" in cls.fieldtypes:
            with pytest.raises(be.BatchEncodeError, match="not supported"):
                be.layout(cls)
            continue
        supported += 1
        cols = random_columns(be.layout(cls), 7, rng)
        seq, sysid, compid = rng.integers(0, 256, size=(3, 7))
        signing = be.Signing(KEY, rng.integers(0, 256, size=7), rng.integers(0, 2**48, size=7, dtype=np.uint64))
        assert be.encode(cls, cols, seq, sysid, compid, signing).frames() == pymavlink_frames(
            cls, cols, seq, sysid, compid, signing
        ), cls.msgname
    assert supported > 200
