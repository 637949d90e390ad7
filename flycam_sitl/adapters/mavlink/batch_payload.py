"""Payloads of the batched MAVLink 2 encoder (batch_encode.py): message layouts read from pymavlink, columns packed.

A :class:`Layout` reads field order, types, array lengths, CRC_EXTRA, id and payload size from the pymavlink message
class (``ordered_fieldnames``; ``fieldtypes`` in ``fieldnames`` order; ``array_lengths`` in wire order;
``crc_extra``, ``id``, ``unpacker.size``) and the defaults of its constructor (the extension fields): pymavlink stays
the one source of message definitions. :func:`pack_payloads` packs the rows of one message kind into one structured,
little-endian numpy array in wire order, every field column converted and checked at once: what pymavlink's
``struct.pack`` rejects (an int out of its type's range or not integral, a finite float too large for a float32)
raises :class:`BatchEncodeError` here too. char[N] fields (STATUSTEXT, PARAM_VALUE, ...) are not supported: no
periodic stream has them.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

# MAVLink C types -> (little-endian numpy dtype, integer range or None for floats)
C_TYPES: dict[str, tuple[str, tuple[int, int] | None]] = {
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
    field_names: frozenset[str]  # of ``fields``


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
        if ctype not in C_TYPES:
            raise BatchEncodeError(f"{cls.msgname}.{name}: {ctype} fields are not supported")  # type: ignore[attr-defined]
        count = max(1, int(lengths[name]))
        fields.append(Field(name, ctype, count, offset))
        offset += np.dtype(C_TYPES[ctype][0]).itemsize * count
    size = int(cls.unpacker.size)  # type: ignore[attr-defined]
    if offset != size:
        raise BatchEncodeError(f"{cls.msgname}: field sizes add up to {offset}, pymavlink packs {size}")  # type: ignore[attr-defined]
    params = inspect.signature(cls.__init__).parameters  # type: ignore[misc]
    defaults: dict[str, Any] = {n: p.default for n, p in params.items() if p.default is not inspect.Parameter.empty}
    dtype = np.dtype(
        {
            "names": [f.name for f in fields],
            "formats": [C_TYPES[f.ctype][0] if f.count == 1 else (C_TYPES[f.ctype][0], (f.count,)) for f in fields],
            "offsets": [f.offset for f in fields],
            "itemsize": size,
        }
    )
    name, msg_id, crc_extra = str(cls.msgname), int(cls.id), int(cls.crc_extra)  # type: ignore[attr-defined]
    field_names = frozenset(f.name for f in fields)
    return Layout(name, msg_id, crc_extra, size, tuple(fields), tuple(names), defaults, dtype, field_names)


# ------------------------------------------------------------------ payload (numpy)
@cache
def _fits(dtype: np.dtype[Any], ctype: str) -> bool:
    """Every value of integer ``dtype`` is in the range of ``ctype`` (no check needed)."""
    lo, hi = C_TYPES[ctype][1] or (0, 0)
    if dtype.kind == "b":
        return True
    info = np.iinfo(dtype)
    return bool(info.min >= lo and info.max <= hi)


def _bad(where: str, f: Field, why: str) -> BatchEncodeError:
    return BatchEncodeError(f"{where}.{f.name}: {why}")


def _column(f: Field, value: Any, b: int, where: str, deferred: list[tuple[Field, NDArray[Any]]],
            floats: list[tuple[Field, NDArray[Any]]] | None = None) -> Any:  # fmt: skip
    """One field's values (an array of shape (), (B,) or (B, count), or a Python scalar that packs as it is),
    checked as pymavlink's struct.pack checks them (int64 columns of shape (B,) are appended to ``deferred`` and
    range-checked together by :func:`_check_deferred`; float64 columns of shape (B,) for a float field are appended
    to ``floats``, when given, and cast and checked together by :func:`_cast_deferred`)."""
    tv = type(value)
    if (tv is int or tv is float) and f.count == 1:  # a Python scalar: checked as the 0-d array it becomes
        fast = _scalar(f, value)
        if fast is not None:
            return fast
    if tv is np.ndarray and f.count == 1 and value.shape == (b,):  # the common case: a column as it is
        a: NDArray[Any] = value
    else:
        a = np.asarray(value)
        shape = (b,) if f.count == 1 else (b, f.count)
        if a.ndim and a.shape != shape:
            try:
                a = np.broadcast_to(a, shape)
            except ValueError:
                raise _bad(where, f, f"shape {a.shape} does not fit {shape}") from None
    kind = a.dtype.kind
    np_type, bounds = C_TYPES[f.ctype]
    if kind not in "biuf":
        raise _bad(where, f, f"{a.dtype} values for a {f.ctype} field")
    if bounds is None:
        if np_type == "<f4" and kind == "f" and a.dtype.itemsize > 4:
            if a.dtype == np.float64 and a.ndim == 1 and floats is not None:
                floats.append((f, a))  # cast and checked with the others by _cast_deferred
                return a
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


F32_MAX = float(np.finfo(np.float32).max)


def _scalar(f: Field, value: float) -> Any:
    """A Python int or float that certainly packs as ``f``'s type as it is (None: let :func:`_column` decide)."""
    np_type, bounds = C_TYPES[f.ctype]
    if bounds is None:
        if type(value) is int and not -(2**53) <= value <= 2**53:  # int64 -> float rounds once, Python's twice
            return None
        if np_type == "<f8" or not math.isfinite(value) or -F32_MAX <= value <= F32_MAX:
            return value
        return None
    if type(value) is int and bounds[0] <= value <= bounds[1] and -(2**63) <= value < 2**63:
        return value
    return None


@cache
def _int64_bounds(ctype: str) -> tuple[int, int]:
    """The range of ``ctype`` clamped to int64 (an int64 column can hold no more)."""
    lo, hi = C_TYPES[ctype][1] or (0, 0)
    return max(lo, -(2**63)), min(hi, 2**63 - 1)


@cache
def _bounds_columns(ctypes: tuple[str, ...]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Low and high int64 bounds of ``ctypes`` as (k, 1) columns (cached: one set per message kind)."""
    lo = np.array([_int64_bounds(c)[0] for c in ctypes], np.int64)[:, None]
    hi = np.array([_int64_bounds(c)[1] for c in ctypes], np.int64)[:, None]
    return lo, hi


def _check_deferred(deferred: list[tuple[Field, NDArray[Any]]], where: str) -> None:
    """Range check of several int64 columns in one reduction (a per-column min/max costs ~3 us each)."""
    if not deferred:
        return
    stacked = np.concatenate([a for _, a in deferred]).reshape(len(deferred), -1)  # faster than np.stack
    lo, hi = _bounds_columns(tuple(f.ctype for f, _ in deferred))
    bad = (stacked < lo) | (stacked > hi)
    if bad.any():
        f = deferred[int(np.argmax(bad.any(axis=1)))][0]
        raise _bad(where, f, f"value out of {f.ctype} range")


def _cast_deferred(floats: list[tuple[Field, NDArray[Any]]], where: str) -> list[NDArray[np.float32]]:
    """The float64 columns of float fields cast to float32 in one C cast (as struct.pack("<f") rounds), checked in
    one reduction: a finite value too large for a float32 raises as pymavlink's OverflowError (a per-column cast and
    check costs ~10 us each)."""
    if not floats:
        return []
    stacked = np.concatenate([a for _, a in floats]).reshape(len(floats), -1)
    with np.errstate(over="ignore", invalid="ignore"):
        f32 = stacked.astype(np.float32)
    inf = np.isinf(f32)
    if inf.any():
        bad = inf & np.isfinite(stacked)
        if bad.any():
            f = floats[int(np.argmax(bad.any(axis=1)))][0]
            raise _bad(where, f, "value too large for a float")  # pymavlink: OverflowError
    return list(f32)


def _columns(lay: Layout, values: Any) -> tuple[dict[str, Any], int]:
    """Normalise the three accepted inputs to a mapping of columns, and the batch size."""
    if isinstance(values, np.ndarray) and values.dtype.names is not None:
        return {n: values[n] for n in values.dtype.names}, len(values)
    if isinstance(values, Mapping):
        sizes = set()
        for v in values.values():  # Python scalars: broadcast
            tv = type(v)
            if tv is np.ndarray:  # the common case, without np.ndim's dispatch
                if v.ndim:
                    sizes.add(v.shape[0])
            elif not isinstance(v, int | float) and np.ndim(v):
                sizes.add(np.shape(v)[0])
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
    unknown = cols.keys() - lay.field_names
    if unknown:
        raise BatchEncodeError(f"{lay.name}: no field {sorted(unknown)[0]}")
    rec = np.zeros(b, dtype=lay.dtype)
    deferred: list[tuple[Field, NDArray[Any]]] = []
    floats: list[tuple[Field, NDArray[Any]]] = []
    for f in lay.fields:
        if f.name in cols:
            held = len(floats)
            column = _column(f, cols[f.name], b, lay.name, deferred, floats)
            if len(floats) == held:  # else a float column cast and written below
                rec[f.name] = column
        elif f.name in lay.defaults:
            rec[f.name] = lay.defaults[f.name]  # pymavlink's own default: valid
        else:
            raise BatchEncodeError(f"{lay.name}: field {f.name} missing (it has no default)")
    for (f, _), column in zip(floats, _cast_deferred(floats, lay.name), strict=True):
        rec[f.name] = column
    _check_deferred(deferred, lay.name)
    out: NDArray[np.uint8] = rec.view(np.uint8).reshape(b, lay.size)
    return out
