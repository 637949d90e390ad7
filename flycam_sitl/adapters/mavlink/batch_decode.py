"""Batched MAVLink decoder of the vehicle's hot inbound kinds, field for field what pymavlink decodes.

The vehicle's hot inbound traffic is SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET (20-50 Hz per vehicle)
and HEARTBEAT. :func:`split_frames` takes one datagram and returns its frames when every byte of it belongs to a
frame pymavlink would accept -- MAVLink 2 (0xFD) or 1 (0xFE), no incompatibility flags (so unsigned), a length that
ends exactly on the next frame or on the end of the datagram, the CRC-16/MCRF4XX over header, payload and the
message's CRC_EXTRA from pymavlink's dialect -- and all of them of the :data:`FAST_IDS` kinds; anything else
(another message, a signed frame, a bad CRC, junk, a truncated frame) returns None and the caller gives the datagram
to pymavlink unchanged, which decides, counts and reports as it always did. :func:`unpack` then decodes the frames
of one kind from several datagrams in one ``numpy.frombuffer`` over their payloads (each zero-extended to the full
length, as pymavlink does with MAVLink 2's trailing-zero truncation, or cut to it when longer): one structured array
in wire order whose columns are the message's fields (tests/mavlink/test_batch_decode.py compares it with pymavlink
on random, truncated, v1, corrupted and concatenated frames).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_payload import Layout, layout

__all__ = [
    "FAST_IDS", "HEARTBEAT", "LAYOUTS", "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET", "Frame", "message", "payload_of",
    "split_frames", "unpack",
]

HEARTBEAT = int(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
SET_POSITION_TARGET = int(mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)
SET_ATTITUDE_TARGET = int(mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET)

#: message id -> wire layout (pymavlink's class: field order and types, payload size, CRC_EXTRA)
LAYOUTS: dict[int, Layout] = {
    HEARTBEAT: layout(mavlink.MAVLink_heartbeat_message),
    SET_POSITION_TARGET: layout(mavlink.MAVLink_set_position_target_local_ned_message),
    SET_ATTITUDE_TARGET: layout(mavlink.MAVLink_set_attitude_target_message),
}
FAST_IDS = frozenset(LAYOUTS)
_EXTRA = {mid: bytes([lay.crc_extra]) for mid, lay in LAYOUTS.items()}
_STX_V2 = int(mavlink.PROTOCOL_MARKER_V2)
_STX_V1 = int(mavlink.PROTOCOL_MARKER_V1)
_HEADER_V2 = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3)
_HEADER_V1 = 6  # magic, len, seq, sysid, compid, msgid


class Frame(NamedTuple):
    """One valid frame of a datagram: ``data[start:end]`` is the whole frame, its payload starts at ``payload``."""

    msg_id: int
    start: int
    end: int
    payload: int


_MCRF4XX: Callable[[bytes | memoryview, int], int] | None = getattr(mavlink, "mcrf4xx", None)  # fastcrc's C code


def _crc_ok(data: bytes, start: int, end: int, extra: bytes) -> bool:
    """pymavlink's CRC-16/MCRF4XX over the frame after the magic, then CRC_EXTRA, against the frame's CRC."""
    if _MCRF4XX is not None:  # what pymavlink's x25crc calls when fastcrc is installed, without its wrapper
        crc = _MCRF4XX(extra, _MCRF4XX(memoryview(data)[start + 1 : end - 2], 0xFFFF))
    else:
        acc = mavlink.x25crc(data[start + 1 : end - 2])
        acc.accumulate(extra)
        crc = int(acc.crc)
    return crc == data[end - 2] | (data[end - 1] << 8)


def split_frames(data: bytes, extras: Mapping[int, bytes] = _EXTRA) -> list[Frame] | None:
    """The frames of one datagram if it is nothing but valid unsigned frames of the fast kinds (``extras``: their
    CRC_EXTRA bytes by message id; default: the vehicle's hot inbound kinds), else None."""
    frames: list[Frame] = []
    i, n = 0, len(data)
    while i < n:
        if n - i < 3:
            return None
        magic, length = data[i], data[i + 1]
        if magic == _STX_V2:
            if data[i + 2] != 0 or n - i < _HEADER_V2:  # incompatibility flags: signed (or unknown)
                return None
            msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            header = _HEADER_V2
        elif magic == _STX_V1:
            if n - i < _HEADER_V1:
                return None
            msg_id, header = data[i + 5], _HEADER_V1
        else:
            return None
        end = i + header + length + 2
        if end > n or msg_id not in extras or not _crc_ok(data, i, end, extras[msg_id]):
            return None
        frames.append(Frame(msg_id, i, end, i + header))
        i = end
    return frames or None


def payload_of(data: bytes, frame: Frame, layouts: Mapping[int, Layout] = LAYOUTS) -> bytes:
    """The payload of ``frame`` at its message's full length: zero-extended (truncated MAVLink 2) or cut."""
    size = layouts[frame.msg_id].size
    body = data[frame.payload : frame.end - 2]
    if len(body) < size:
        return body + bytes(size - len(body))
    return body[:size]


def unpack(msg_id: int, payloads: list[bytes]) -> NDArray[Any]:
    """The payloads (each from :func:`payload_of`) of one message kind as one structured array, one row each."""
    lay = LAYOUTS[msg_id]
    return np.frombuffer(b"".join(payloads), dtype=lay.dtype, count=len(payloads))


def message(data: bytes, frame: Frame, row: tuple[Any, ...]) -> mavlink.MAVLink_message:
    """The pymavlink message object of ``frame`` (``row``: its record of :func:`unpack` as ``tolist()`` gives it),
    built as pymavlink's ``MAVLink.decode`` builds it: fields, raw frame, payload, CRC and header."""
    cls = mavlink.mavlink_map[frame.msg_id]
    lay = LAYOUTS[frame.msg_id]
    values = (x.tolist() if isinstance(x, np.ndarray) else x for x in row)  # array fields (q) as lists
    wire = dict(zip((f.name for f in lay.fields), values, strict=True))
    msg = cls(*(wire[name] for name in lay.names))
    buf = bytearray(data[frame.start : frame.end])
    header = frame.payload - frame.start
    if header == _HEADER_V2:
        incompat, compat, seq, sysid, compid = buf[2], buf[3], buf[4], buf[5], buf[6]
    else:
        incompat, compat, seq, sysid, compid = 0, 0, buf[2], buf[3], buf[4]
    msg._signed = False
    msg._msgbuf = buf
    msg._payload = buf[6:-2]
    msg._crc = buf[-2] | (buf[-1] << 8)
    msg._header = mavlink.MAVLink_header(frame.msg_id, incompat, compat, buf[1], seq, sysid, compid)
    return msg
