"""Batched MAVLink 2 encoder: B frames of one message kind in one vectorised pass, byte-identical to pymavlink.

pymavlink stays the one source of message definitions: a :class:`Layout` reads field order, types, array lengths,
CRC_EXTRA, id and payload size from the pymavlink message class (``ordered_fieldnames``, ``fieldtypes``,
``array_lengths``, ``crc_extra``, ``id``, ``unpacker.size``) and the defaults of its constructor (the extension
fields). :func:`encode` then

1. packs the payloads of all rows with numpy (one structured, little-endian array in wire order; every field column
   converted and checked at once: what pymavlink's ``struct.pack`` rejects - an int out of its type's range or not
   integral, a finite float too large for a float32 - raises :class:`BatchEncodeError` here too);
2. builds every frame in one numba kernel: MAVLink 2 trailing-zero truncation (at least 1 payload byte), header
   (0xFD, len, incompat flags, compat flags, seq, sysid, compid, 24-bit msgid), CRC-16/MCRF4XX over the header after
   the magic + payload + CRC_EXTRA, and with signing the link id and 48-bit timestamp;
3. with signing, computes the 6-byte signatures with hashlib (SHA-256 of key + frame up to the timestamp; one
   ``copy()`` of the keyed hash per frame, ~1 us: SHA-256 across rows in numpy costs more than that).

The caller owns the per-link counters: it passes each row's sequence number (and signing timestamp) and advances
them by one per frame, as pymavlink's ``MAVLink.seq`` and ``signing.timestamp`` advance per packed message.
char[N] fields (STATUSTEXT, PARAM_VALUE, ...) are not supported: no periodic stream has them.
"""

from __future__ import annotations

import hashlib
import inspect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

HEADER_LEN = 10  # MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, msgid (3)
SIGNATURE_LEN = 13  # link id, 48-bit timestamp, 6 bytes of SHA-256
IFLAG_SIGNED = 0x01

# MAVLink C types -> (little-endian numpy dtype, integer range or None for floats)
_TYPES: dict[str, tuple[str, tuple[int, int] | None]] = {
    "uint8_t": ("<u1", (0, 2**8 - 1)),
    "int8_t": ("<i1", (-(2**7), 2**7 - 1)),
    "uint16_t": ("<u2", (0, 2**16 - 1)),
    "int16_t": ("<i2", (-(2**15), 2**15 - 1)),
    "uint32_t": ("<u4", (0, 2**32 - 1)),
    "int32_t": ("<i4", (-(2**31), 2**31 - 1)),
    "uint64_t": ("<u8", (0, 2**64 - 1)),
    "int64_t": ("<i8", (-(2**63), 2**63 - 1)),
    "float": ("<f4", None),
    "double": ("<f8", None),
}


class BatchEncodeError(ValueError):
    """A field value pymavlink would refuse to pack (or a layout this encoder does not support)."""


@dataclass(frozen=True)
class Field:
    name: str
    ctype: str
    count: int  # 1 for a scalar, N for an array field
    offset: int  # in the payload (wire order)


@dataclass(frozen=True)
class Layout:
    """Wire layout of one pymavlink message class."""

    name: str
    msg_id: int
    crc_extra: int
    size: int  # untruncated payload length
    fields: tuple[Field, ...]  # in wire order
    names: tuple[str, ...]  # in the constructor's order (pymavlink's ``fieldnames``)
    defaults: Mapping[str, Any]  # constructor defaults (extension fields)
    dtype: np.dtype[Any]  # structured, packed, little-endian, itemsize == size


@cache
def layout(cls: type) -> Layout:
    """The :class:`Layout` of a pymavlink message class (cached)."""
    names: list[str] = list(cls.fieldnames)  # type: ignore[attr-defined]
    types = dict(zip(names, cls.fieldtypes, strict=True))  # type: ignore[attr-defined]
    # pymavlink lists fieldtypes in fieldnames order but array_lengths in wire (ordered_fieldnames) order
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # type: ignore[attr-defined]
    fields = []
    offset = 0
    for name in cls.ordered_fieldnames:  # type: ignore[attr-defined]
        ctype = types[name]
        if ctype not in _TYPES:
            raise BatchEncodeError(f"{cls.msgname}.{name}: {ctype} fields are not supported")  # type: ignore[attr-defined]
        count = max(1, int(lengths[name]))
        fields.append(Field(name, ctype, count, offset))
        offset += np.dtype(_TYPES[ctype][0]).itemsize * count
    size = int(cls.unpacker.size)  # type: ignore[attr-defined]
    if offset != size:
        raise BatchEncodeError(f"{cls.msgname}: field sizes add up to {offset}, pymavlink packs {size}")  # type: ignore[attr-defined]
    params = inspect.signature(cls.__init__).parameters  # type: ignore[misc]
    defaults: dict[str, Any] = {n: p.default for n, p in params.items() if p.default is not inspect.Parameter.empty}
    dtype = np.dtype(
        {
            "names": [f.name for f in fields],
            "formats": [_TYPES[f.ctype][0] if f.count == 1 else (_TYPES[f.ctype][0], (f.count,)) for f in fields],
            "offsets": [f.offset for f in fields],
            "itemsize": size,
        }
    )
    return Layout(
        str(cls.msgname), int(cls.id), int(cls.crc_extra), size, tuple(fields), tuple(names), defaults, dtype  # type: ignore[attr-defined]
    )


# ------------------------------------------------------------------ payload (numpy)
@cache
def _fits(dtype: np.dtype[Any], ctype: str) -> bool:
    """Every value of integer ``dtype`` is in the range of ``ctype`` (no check needed)."""
    lo, hi = _TYPES[ctype][1] or (0, 0)
    if dtype.kind == "b":
        return True
    info = np.iinfo(dtype)
    return bool(info.min >= lo and info.max <= hi)


def _bad(where: str, f: Field, why: str) -> BatchEncodeError:
    return BatchEncodeError(f"{where}.{f.name}: {why}")


def _column(f: Field, value: Any, b: int, where: str, deferred: list[tuple[Field, NDArray[Any]]]) -> NDArray[Any]:
    """One field's values, of shape (), (B,) or (B, count), checked as pymavlink's struct.pack checks them (int64
    columns of shape (B,) are appended to ``deferred`` and range-checked together by :func:`_check_deferred`)."""
    a = np.asarray(value)
    shape = (b,) if f.count == 1 else (b, f.count)
    if a.ndim and a.shape != shape:
        try:
            a = np.broadcast_to(a, shape)
        except ValueError:
            raise _bad(where, f, f"shape {a.shape} does not fit {shape}") from None
    kind = a.dtype.kind
    np_type, bounds = _TYPES[f.ctype]
    if kind not in "biuf":
        raise _bad(where, f, f"{a.dtype} values for a {f.ctype} field")
    if bounds is None:
        if np_type == "<f4" and kind == "f" and a.dtype.itemsize > 4:
            with np.errstate(over="ignore", invalid="ignore"):
                f32 = a.astype(np.float32)  # a C cast, as struct.pack("<f") rounds
            if np.isinf(f32).any() and bool(np.any(np.isinf(f32) & np.isfinite(a))):
                raise _bad(where, f, "value too large for a float")  # pymavlink: OverflowError
            return f32
        return a
    lo, hi = bounds
    if kind == "f":
        with np.errstate(invalid="ignore"):
            ok = bool(np.all((a == np.trunc(a)) & (a >= lo) & (a <= hi)))  # NaN and inf fail
        if not ok:
            raise _bad(where, f, f"non-integral or out-of-range value for a {f.ctype} field")
    elif not _fits(a.dtype, f.ctype) and a.size:
        if a.dtype == np.int64 and a.ndim == 1:
            deferred.append((f, a))
        elif int(a.min()) < lo or int(a.max()) > hi:
            raise _bad(where, f, f"value out of {f.ctype} range")
    return a


@cache
def _int64_bounds(ctype: str) -> tuple[int, int]:
    """The range of ``ctype`` clamped to int64 (an int64 column can hold no more)."""
    lo, hi = _TYPES[ctype][1] or (0, 0)
    return max(lo, -(2**63)), min(hi, 2**63 - 1)


def _check_deferred(deferred: list[tuple[Field, NDArray[Any]]], where: str) -> None:
    """Range check of several int64 columns in one reduction (a per-column min/max costs ~3 us each)."""
    if not deferred:
        return
    stacked = np.concatenate([a for _, a in deferred]).reshape(len(deferred), -1)  # faster than np.stack
    lo = np.array([_int64_bounds(f.ctype)[0] for f, _ in deferred])
    hi = np.array([_int64_bounds(f.ctype)[1] for f, _ in deferred])
    bad = (stacked < lo[:, None]) | (stacked > hi[:, None])
    if bad.any():
        f = deferred[int(np.argmax(bad.any(axis=1)))][0]
        raise _bad(where, f, f"value out of {f.ctype} range")


def _columns(lay: Layout, values: Any) -> tuple[dict[str, Any], int]:
    """Normalise the three accepted inputs to a mapping of columns, and the batch size."""
    if isinstance(values, np.ndarray) and values.dtype.names is not None:
        return {n: values[n] for n in values.dtype.names}, len(values)
    if isinstance(values, Mapping):
        shapes = (v.shape if isinstance(v, np.ndarray) else np.shape(v) for v in values.values())
        sizes = {shape[0] for shape in shapes if shape}
        if len(sizes) > 1:
            raise BatchEncodeError(f"{lay.name}: columns of different lengths {sorted(sizes)}")
        return dict(values), (sizes.pop() if sizes else 1)
    a = np.asarray(values)
    by_name = {f.name: f for f in lay.fields}
    width = sum(by_name[n].count for n in lay.names)
    if a.ndim != 2 or a.shape[1] != width:
        raise BatchEncodeError(f"{lay.name}: expected a (B, {width}) array in fieldnames order, got {a.shape}")
    cols: dict[str, Any] = {}
    j = 0
    for n in lay.names:
        c = by_name[n].count
        cols[n] = a[:, j] if c == 1 else a[:, j : j + c]
        j += c
    return cols, a.shape[0]


def pack_payloads(lay: Layout, values: Any) -> NDArray[np.uint8]:
    """(B, size) untruncated payloads in wire order from a structured array, a mapping of columns (scalars
    broadcast; missing fields take the constructor's default) or a (B, F) array in ``fieldnames`` order."""
    cols, b = _columns(lay, values)
    unknown = set(cols) - {f.name for f in lay.fields}
    if unknown:
        raise BatchEncodeError(f"{lay.name}: no field {sorted(unknown)[0]}")
    rec = np.zeros(b, dtype=lay.dtype)
    deferred: list[tuple[Field, NDArray[Any]]] = []
    for f in lay.fields:
        if f.name in cols:
            rec[f.name] = _column(f, cols[f.name], b, lay.name, deferred)
        elif f.name in lay.defaults:
            rec[f.name] = lay.defaults[f.name]  # pymavlink's own default: valid
        else:
            raise BatchEncodeError(f"{lay.name}: field {f.name} missing (it has no default)")
    _check_deferred(deferred, lay.name)
    out: NDArray[np.uint8] = rec.view(np.uint8).reshape(b, lay.size)
    return out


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
    return FrameBatch(out.tobytes(), offsets)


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
