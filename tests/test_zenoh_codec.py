"""Codec round trips and rejection of garbage (no sockets)."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest

from flycam_sitl.adapters.zenoh_bus import codec, keys


def _agent(**kw: object) -> codec.AgentState:
    base = dict(agent_id=7, t=12.34, x=np.array([1.0, -2.0, -7.0]), v=np.array([0.1, 0.2, -0.3]),
                q=np.array([math.cos(0.3), 0.0, 0.0, math.sin(0.3)]), flags=codec.FLAG_AIRBORNE, seq=41)
    base.update(kw)
    return codec.AgentState(**base)  # type: ignore[arg-type]


def _target() -> codec.TargetState:
    return codec.TargetState(t=3.0, x=np.array([5.0, 0.5, -1.0]), v=np.array([0.04, 0.0, 0.0]),
                             a=np.array([0.0, 0.01, 0.0]), q=np.array([1.0, 0.0, 0.0, 0.0]),
                             omega=np.array([0.0, 0.0, 0.2]), size=np.array([4.0, 2.0, 1.5]), seq=9,
                             alpha=np.array([0.0, 0.0, -0.1]), t0=1.5, flags=codec.TARGET_STARTED)


def test_agent_round_trip() -> None:
    s = _agent()
    buf = codec.encode_agent(s)
    assert len(buf) == codec.AGENT_SIZE == 84
    d = codec.decode_agent(buf)
    assert (d.agent_id, d.seq, d.flags, d.t) == (7, 41, codec.FLAG_AIRBORNE, 12.34)
    np.testing.assert_array_equal(d.x, s.x)
    np.testing.assert_array_equal(d.v, s.v)
    np.testing.assert_allclose(d.q, s.q, atol=1e-7)  # quaternion travels as f32


def test_target_round_trip() -> None:
    s = _target()
    d = codec.decode_target(codec.encode_target(s))
    assert len(codec.encode_target(s)) == codec.TARGET_SIZE
    for name in ("x", "v", "a", "q", "omega", "alpha", "size"):
        np.testing.assert_array_equal(getattr(d, name), getattr(s, name))
    assert d.t == 3.0 and d.seq == 9 and d.t0 == 1.5 and d.started


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda b: b[:-1], "bytes"),
        (lambda b: b + b"\0", "bytes"),
        (lambda b: b"XX" + b[2:], "magic"),
        (lambda b: b[:2] + bytes([2]) + b[3:], "version"),
        (lambda b: b[:3] + bytes([codec.KIND_TARGET]) + b[4:], "kind"),
        (lambda b: b[:8] + struct.pack("<d", math.nan) + b[16:], "non-finite"),
        (lambda b: b[:20] + struct.pack("<d", math.inf) + b[28:], "non-finite"),
        (lambda b: b[:20] + struct.pack("<d", 1e300) + b[28:], "out-of-range"),
        (lambda b: b[:8] + struct.pack("<d", -1.0) + b[16:], "negative time"),
        (lambda b: b[:68] + struct.pack("<4f", 0.0, 0.0, 0.0, 0.0), "quaternion"),
        (lambda b: b"", "shorter"),
    ],
)
def test_agent_rejects(mutate, reason) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(codec.PayloadError, match=reason):
        codec.decode_agent(mutate(codec.encode_agent(_agent())))


def test_target_rejects_bad_size_and_nan() -> None:
    good = codec.encode_target(_target())
    with pytest.raises(codec.PayloadError, match="size"):
        codec.decode_target(good[:-8] + struct.pack("<d", 0.0))
    with pytest.raises(codec.PayloadError, match="non-finite"):
        codec.decode_target(good[:28] + struct.pack("<d", math.nan) + good[36:])
    with pytest.raises(codec.PayloadError, match="t0"):
        codec.decode_target(good[:20] + struct.pack("<d", 5.0) + good[28:])  # t0 after t
    with pytest.raises(codec.PayloadError, match="kind"):
        codec.decode_target(codec.encode_agent(_agent()))


def test_random_garbage_never_decodes_to_nonfinite() -> None:
    rng = random.Random(4)
    good = codec.encode_agent(_agent())
    ok = 0
    for _ in range(5000):
        b = bytearray(good)
        for _ in range(rng.randint(1, 6)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        try:
            d = codec.decode_agent(bytes(b))
        except codec.PayloadError:
            continue
        ok += 1
        assert np.all(np.isfinite(np.r_[d.x, d.v, d.q, d.t]))
        assert np.all(np.abs(d.x) <= codec.MAX_ABS)
    assert ok < 5000  # most flips hit checked fields or the floats' exponents


def test_encode_refuses_nonfinite() -> None:
    with pytest.raises(codec.PayloadError):
        codec.encode_agent(_agent(x=np.array([math.nan, 0.0, 0.0])))


def test_keys() -> None:
    assert keys.agent_state("fc6", (2, -1, -1), 3) == "flycam/fc6/cell/2/-1/-1/agent/3"
    assert keys.parse_agent_key("flycam/fc6/cell/2/-1/-1/agent/3") == (3, (2, -1, -1))
    assert keys.parse_agent_key("@flycam/fc6/alive/cell/0/0/-1/agent/11") == (11, (0, 0, -1))
    assert keys.agent_id_from_key(keys.agent_alive("fc6", (5, 6, -2), 11)) == 11
    for bad in ("flycam/fc6/cell/0/0/x/agent/3", "flycam/fc6/cell/0/0/0/agent/-3", "flycam/fc6/cell/0/0/agent/3",
                "flycam/fc6/agent/3/state", "flycam/fc6/target/state", "flycam/fc6/cell/0/0/99999999/agent/3",
                "flycam/fc6/cell/0/0/0/agent/--1", "flycam/fc6/cell/0/0/0/agent/"):
        assert keys.parse_agent_key(bad) is None, bad
    assert keys.target_alive("fc6").startswith("@flycam/")
    assert keys.cell_of((7.9, -0.1, -7.0), 8.0) == (0, -1, -1)
    # the cells within a radius: the own cell and its face neighbours at 1 m from a face, never a far corner
    near = keys.cells_near((1.0, 1.0, -4.0), 1.2, 8.0)
    assert near == {(0, 0, -1), (-1, 0, -1), (0, -1, -1)}  # the corner cell (-1, -1, -1) is 1.41 m away
    assert len(keys.cells_near((4.0, 4.0, -4.0), 8.0, 8.0)) == 27
    assert keys.cell_distance((-1.0, 4.0, -4.0), (0, 0, -1), 8.0) == 1.0
    with pytest.raises(ValueError, match="fleet"):
        keys.agent_state("a/b", (0, 0, 0), 1)
