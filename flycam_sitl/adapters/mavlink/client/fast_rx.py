"""The agent's hot telemetry read without pymavlink's byte-wise parser, message for message what pymavlink decodes.

An agent reads, per law tick, one datagram of LOCAL_POSITION_NED + ATTITUDE_QUATERNION + HIGHRES_IMU (the SITL puts
the streams of one rate in the same frames), and HEARTBEAT and EXTENDED_SYS_STATE at 1-5 Hz. pymavlink parses every
byte of them in Python (``parse_char``, ``__parse_char_legacy``, ``decode``). :func:`decode` takes one datagram and,
when every byte of it is a valid unsigned frame of the :data:`HOT_IDS` kinds (batch_decode.split_frames: magic,
length, CRC-16/MCRF4XX with CRC_EXTRA), unpacks each frame's payload with pymavlink's own ``struct`` unpacker of the
message class (zero-extended as pymavlink does MAVLink 2's trailing-zero truncation) into a :class:`HotMessage` with
the same fields, type and source ids; anything else returns None and the datagram goes to pymavlink unchanged.
:class:`UdpReader` reads datagrams off a pymavlink UDP connection as ``mavudp.recv`` does (its client bookkeeping
included, so replies go where they went), for the times pymavlink holds no partial frame
(tests/test_agent_link_fast.py compares with pymavlink on random, truncated, v1, corrupted and mixed datagrams).
"""

from __future__ import annotations

import errno
import socket
import time
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_decode import payload_of, split_frames
from flycam_sitl.adapters.mavlink.batch_payload import Layout, layout

HOT_IDS = (int(mavlink.MAVLINK_MSG_ID_HEARTBEAT), int(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
           int(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION), int(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU),
           int(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE))  # fmt: skip
_CLASSES: dict[int, Any] = {mid: mavlink.mavlink_map[mid] for mid in HOT_IDS}
LAYOUTS: dict[int, Layout] = {mid: layout(cls) for mid, cls in _CLASSES.items()}
_EXTRAS = {mid: bytes([lay.crc_extra]) for mid, lay in LAYOUTS.items()}
_WIRE_NAMES = {mid: tuple(f.name for f in lay.fields) for mid, lay in LAYOUTS.items()}
_COUNTS = {mid: tuple(f.count for f in lay.fields) for mid, lay in LAYOUTS.items()}
_HEADER_V2 = 10


class HotMessage:
    """One decoded hot frame: its fields as attributes (array fields as lists, as pymavlink gives them), and the
    ``get_type``/``get_srcSystem``/``get_srcComponent``/``get_msgId`` a client reads of a pymavlink message."""

    def __init__(self, msg_id: int, src: int, comp: int, fields: dict[str, Any]) -> None:
        self.__dict__.update(fields)
        self._msg_id, self._src, self._comp = msg_id, src, comp
        self._type = str(_CLASSES[msg_id].msgname)

    def __getattr__(self, name: str) -> Any:  # only for a field the message does not have (typing: any field)
        raise AttributeError(f"{self._type} has no field {name!r}")

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's name
        return self._msg_id

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._comp


def _starts(mid: int) -> dict[str, int]:
    out, k = {}, 0
    for name, count in zip(_WIRE_NAMES[mid], _COUNTS[mid], strict=True):
        out[name] = k
        k += count
    return out


#: where each field starts in the flat tuple of pymavlink's unpacker (wire order), by message id and field name
INDEX: dict[int, dict[str, int]] = {mid: _starts(mid) for mid in HOT_IDS}

#: one decoded hot frame: (message id, source system, source component, its flat unpacked fields, wire order)
Flat = tuple[int, int, int, tuple[Any, ...]]


def decode_flat(data: bytes) -> list[Flat] | None:
    """:func:`decode` without the message objects: each frame's ids and its fields as pymavlink's unpacker gives
    them (read them with :data:`INDEX`); None as for :func:`decode`."""
    frames = split_frames(data, _EXTRAS)
    if frames is None:
        return None
    out = []
    for f in frames:
        if f.payload - f.start == _HEADER_V2:
            src, comp = data[f.start + 5], data[f.start + 6]
        else:
            src, comp = data[f.start + 3], data[f.start + 4]
        out.append((f.msg_id, src, comp, _CLASSES[f.msg_id].unpacker.unpack(payload_of(data, f, LAYOUTS))))
    return out


def message(flat: Flat) -> HotMessage:
    """The :class:`HotMessage` of one :func:`decode_flat` frame."""
    mid, src, comp, vals = flat
    out: dict[str, Any] = {}
    k = 0
    for name, count in zip(_WIRE_NAMES[mid], _COUNTS[mid], strict=True):
        out[name] = vals[k] if count == 1 else list(vals[k : k + count])
        k += count
    return HotMessage(mid, src, comp, out)


def decode(data: bytes) -> list[HotMessage] | None:
    """The messages of one datagram if it holds nothing but valid unsigned frames of the hot kinds, else None."""
    flat = decode_flat(data)
    return None if flat is None else [message(f) for f in flat]


class UdpReader:
    """Datagrams of a pymavlink UDP connection read as ``mavudp.recv`` reads them, while that is equivalent: a UDP
    link, past its first datagram (pymavlink's protocol detection), with no partial frame buffered in pymavlink and
    no signing (a signed link's checks are pymavlink's)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn

    @property
    def usable(self) -> bool:
        conn = self.conn
        return (isinstance(conn, mavutil.mavudp) and not conn.first_byte and conn.mav.buf_len() == 0
                and conn.mav.signing.secret_key is None)  # fmt: skip

    def recv(self) -> bytes:
        """One datagram, or b"" when none is waiting (what ``mavudp.recv`` does, client bookkeeping included)."""
        conn = self.conn
        try:
            data, addr = conn.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
        except OSError as exc:
            if isinstance(exc, socket.error) and exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return b""
            raise
        if conn.udp_server:
            conn.clients.add(addr)
            conn.clients_last_alive[addr] = time.time()
        elif conn.broadcast:
            conn.last_address = addr
        return bytes(data)
