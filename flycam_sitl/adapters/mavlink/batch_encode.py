"""Batched MAVLink 2 encoder: B frames of one message kind in one vectorised pass, byte-identical to pymavlink.

pymavlink stays the one source of message definitions (batch_payload.py reads each message's layout from its class).
:func:`encode` then

1. packs the payloads of all rows with numpy (batch_payload.pack_payloads: one structured little-endian array in wire
   order, every column checked as pymavlink's ``struct.pack`` checks it, else :class:`BatchEncodeError`);
2. builds every frame in one numba kernel: MAVLink 2 trailing-zero truncation (at least 1 payload byte), header
   (0xFD, len, incompat flags, compat flags, seq, sysid, compid, 24-bit msgid), CRC-16/MCRF4XX over the header after
   the magic + payload + CRC_EXTRA, and with signing the link id and 48-bit timestamp;
3. with signing, computes the 6-byte signatures with hashlib (SHA-256 of key + frame up to the timestamp; one
   ``copy()`` of the keyed hash per frame, ~0.7 us; a numba SHA-256 kernel measured no faster at B = 1000).

The caller owns the per-link counters: it passes each row's sequence number (and signing timestamp) and advances
them by one per frame, as pymavlink's ``MAVLink.seq`` and ``signing.timestamp`` advance per packed message.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flycam_sitl.adapters.mavlink.batch_payload import C_TYPES, BatchEncodeError, Field, Layout, layout, pack_payloads

__all__ = [
    "C_TYPES",
    "BatchEncodeError",
    "Field",
    "FrameBatch",
    "Layout",
    "Signing",
    "encode",
    "encode_array",
    "encode_for",
    "layout",
    "pack_payloads",
]

HEADER_LEN = 10  # MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, msgid (3)
SIGNATURE_LEN = 13  # link id, 48-bit timestamp, 6 bytes of SHA-256
IFLAG_SIGNED = 0x01


# ------------------------------------------------------------------ frames (numba)
def _crc_table() -> NDArray[np.int64]:
    """CRC-16/MCRF4XX (reflected 0x8408, pymavlink's x25crc) per byte: crc = (crc >> 8) ^ T[(crc ^ b) & 0xFF]."""
    table = np.zeros(256, np.int64)
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table[i] = crc
    return table


_CRC_TABLE = _crc_table()  # a global: numba freezes it into the kernel


@numba.njit(cache=True, nogil=True)
def _frames_kernel(
    payload: NDArray[np.uint8],
    seq: NDArray[np.int64],
    sysid: NDArray[np.int64],
    compid: NDArray[np.int64],
    msg_id: int,
    crc_extra: int,
    signed: bool,
    link_id: NDArray[np.int64],
    timestamp: NDArray[np.uint64],
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    b, size = payload.shape
    plen = np.empty(b, np.int64)
    offsets = np.empty(b + 1, np.int64)
    offsets[0] = 0
    extra = SIGNATURE_LEN if signed else 0
    for i in range(b):
        n = size
        while n > 1 and payload[i, n - 1] == 0:
            n -= 1
        plen[i] = n
        offsets[i + 1] = offsets[i] + HEADER_LEN + n + 2 + extra
    out = np.zeros(offsets[b], np.uint8)
    for i in range(b):
        o = offsets[i]
        n = plen[i]
        out[o] = 0xFD
        out[o + 1] = n
        out[o + 2] = IFLAG_SIGNED if signed else 0
        out[o + 3] = 0
        out[o + 4] = seq[i] & 0xFF
        out[o + 5] = sysid[i] & 0xFF
        out[o + 6] = compid[i] & 0xFF
        out[o + 7] = msg_id & 0xFF
        out[o + 8] = (msg_id >> 8) & 0xFF
        out[o + 9] = (msg_id >> 16) & 0xFF
        for k in range(n):
            out[o + HEADER_LEN + k] = payload[i, k]
        crc = 0xFFFF
        for k in range(1, HEADER_LEN + n):
            crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ out[o + k]) & 0xFF]
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ crc_extra) & 0xFF]
        c = o + HEADER_LEN + n
        out[c] = crc & 0xFF
        out[c + 1] = crc >> 8
        if signed:
            out[c + 2] = link_id[i] & 0xFF
            t = timestamp[i]
            for k in range(6):
                out[c + 3 + k] = (t >> np.uint64(8 * k)) & np.uint64(0xFF)
    return out, offsets


@dataclass(frozen=True)
class Signing:
    """Signing of a batch: one secret key; per row the link id and the link's signing timestamp (10 us units since
    2015), which the caller then advances by one per frame as pymavlink does."""

    key: bytes
    link_id: ArrayLike
    timestamp: ArrayLike


@dataclass(frozen=True)
class FrameBatch:
    """B frames back to back in one buffer: frame i is ``data[offsets[i]:offsets[i + 1]]``."""

    data: bytes
    offsets: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def frames(self) -> list[bytes]:
        d, o = self.data, self.offsets.tolist()
        return [d[o[i] : o[i + 1]] for i in range(len(o) - 1)]

    def views(self) -> list[memoryview]:
        m, o = memoryview(self.data), self.offsets.tolist()
        return [m[o[i] : o[i + 1]] for i in range(len(o) - 1)]


def _ids(x: ArrayLike, b: int, dtype: type[np.integer[Any]] = np.int64) -> NDArray[Any]:
    """A per-row integer array of length ``b`` (contiguous, ``dtype``) from a scalar or a sequence."""
    if isinstance(x, np.ndarray) and x.dtype == dtype and x.shape == (b,) and x.flags.c_contiguous:
        return x
    if isinstance(x, int | np.integer):
        return np.full(b, x, dtype)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=dtype), (b,)))


def _sign(out: NDArray[np.uint8], offsets: NDArray[np.int64], key: bytes) -> None:
    """Write the 6 signature bytes of every frame (hashlib; the kernel wrote link id and timestamp)."""
    base = hashlib.sha256(key)
    mv = out.data
    ends = (offsets[1:] - 6).tolist()
    digests = []
    for start, end in zip(offsets[:-1].tolist(), ends, strict=True):
        h = base.copy()
        h.update(mv[start:end])
        digests.append(h.digest()[:6])
    sig = np.frombuffer(b"".join(digests), np.uint8).reshape(-1, 6)
    out[np.asarray(ends)[:, None] + np.arange(6)] = sig


def encode(
    cls: type,
    values: Any,
    seq: ArrayLike,
    sysid: ArrayLike,
    compid: ArrayLike = 1,
    signing: Signing | None = None,
) -> FrameBatch:
    """B MAVLink 2 frames of message class ``cls`` (see :func:`pack_payloads` for ``values``); ``seq``, ``sysid``,
    ``compid`` are per row (or scalars); the frames equal ``cls(...).pack(mav)`` byte for byte."""
    out, offsets = encode_array(cls, values, seq, sysid, compid, signing)
    return FrameBatch(out.tobytes(), offsets)


def encode_array(
    cls: type,
    values: Any,
    seq: ArrayLike,
    sysid: ArrayLike,
    compid: ArrayLike = 1,
    signing: Signing | None = None,
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """:func:`encode` without the copy into ``bytes``: the frames back to back in one uint8 array, and the offsets
    (frame i is ``out[offsets[i]:offsets[i + 1]]``)."""
    lay = layout(cls)
    payload = np.ascontiguousarray(pack_payloads(lay, values))
    b = payload.shape[0]
    if signing is None:
        link_id, stamp = np.zeros(b, np.int64), np.zeros(b, np.uint64)
    else:
        link_id = _ids(signing.link_id, b)
        stamp = _ids(signing.timestamp, b, np.uint64)
    out, offsets = _frames_kernel(
        payload, _ids(seq, b), _ids(sysid, b), _ids(compid, b), lay.msg_id, lay.crc_extra, signing is not None,
        link_id, stamp,
    )  # fmt: skip
    if signing is not None and b:
        _sign(out, offsets, signing.key)
    return out, offsets


def encode_for(cls: type, values: Any, mavs: Sequence[Any]) -> FrameBatch:
    """Frames of ``cls`` for the pymavlink ``MAVLink`` objects of B links (row i for ``mavs[i]``), taking each
    link's seq, srcSystem, srcComponent and signing state and advancing them as ``Link.queue`` does (seq + 1, and
    with signing timestamp + 1, per frame; a link listed twice gets consecutive numbers). The links of one batch
    must agree on signing (all off, or all on with one key)."""
    b = len(mavs)
    seq = np.empty(b, np.int64)
    sysid = np.empty(b, np.int64)
    compid = np.empty(b, np.int64)
    signed = bool(b) and bool(mavs[0].signing.sign_outgoing)
    key = mavs[0].signing.secret_key if signed else None
    link_id = np.zeros(b, np.int64)
    stamp = np.zeros(b, np.uint64)
    for i, mav in enumerate(mavs):
        sg = mav.signing
        if bool(sg.sign_outgoing) != signed or (signed and sg.secret_key != key):
            raise BatchEncodeError("links of one batch differ in signing")
        seq[i] = mav.seq
        mav.seq = (mav.seq + 1) & 0xFF
        sysid[i] = mav.srcSystem
        compid[i] = mav.srcComponent
        if signed:
            link_id[i] = sg.link_id
            stamp[i] = sg.timestamp
            sg.timestamp += 1
    return encode(cls, values, seq, sysid, compid, Signing(key, link_id, stamp) if key is not None else None)
