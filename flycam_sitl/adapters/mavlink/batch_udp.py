"""UDP system calls of many sockets in one compiled loop: libc ``sendto`` / ``recvfrom`` called from numba.

A Python ``sock.sendto`` costs ~2.3 us on the 2-core dev machine where the system call itself (a loopback delivery
included) costs ~1.7; a Python ``recv`` loop ~2.3 us per datagram (the ``BlockingIOError`` that ends it included)
where the call costs ~0.8. For a fleet of hundreds of sockets that difference is the per-datagram Python, so the
fleet's telemetry flush (adapters/mavlink/link_out.py) and the fleet benchmark's client call libc directly, on the
same non-blocking file descriptors the ``socket`` objects own (nothing is re-opened, bound or connected here).

- :func:`send_each`: datagram i = ``data[offsets[i]:offsets[i + 1]]`` to the IPv4 address ``addrs[i]`` (a 16-byte
  ``sockaddr_in``, :func:`sockaddr`) from ``fds[i]``; returns per datagram the bytes sent or -1 (an error: the
  caller counts it, as ``Link._sendto`` counts an ``OSError``).
- :func:`recv_many`: reads up to ``per_fd`` waiting datagrams of each fd (until ``EAGAIN`` or an error, e.g. an
  ICMP error reported on the socket: what is left waits for the next readiness event) into one buffer; per datagram
  its fd's index, offset, length and source (IPv4 address and port), so that the caller hands each one on as a
  ``recvfrom`` would have returned it.
- :func:`drain_count`: reads every datagram waiting on each fd (until ``EAGAIN``) and counts the MAVLink frames of
  our fleet's datagrams (whole frames back to back), discarding the bytes: the benchmark client's GCS ports.
- :func:`drain_scan`: the same, and per fd (one vehicle each) the latest ATTITUDE ``time_boot_ms`` and HEARTBEAT
  ``custom_mode`` / ``base_mode`` of the frames whose CRC (with the message's CRC_EXTRA) is right, read as pymavlink
  decodes them (a MAVLink 2 payload cut of its trailing zeros read as zeros; :func:`scan_frames` on one datagram):
  the benchmark client watches every vehicle's sim clock and mode without a pymavlink parse per message.

Linux (and any libc with BSD sockets): ``sendto`` and ``recvfrom`` are found by name in the running process.
"""

from __future__ import annotations

import socket
from typing import Any

import numba
import numpy as np
from numba import types
from numpy.typing import NDArray

__all__ = [
    "SOCKADDR_LEN",
    "address",
    "crc_ok",
    "drain_count",
    "drain_scan",
    "frames_in",
    "recv_many",
    "recvfrom",
    "scan_frames",
    "scratch_buffer",
    "send_each",
    "sendto",
    "sockaddr",
]

SOCKADDR_LEN = 16  # sizeof(struct sockaddr_in)
_MAX_DATAGRAM = 65536

# resolved by symbol name when the kernels are linked (libc is loaded in every CPython process): cacheable, unlike
# ctypes function pointers; pointers are passed as 64-bit integers (the x86-64 / aarch64 calling conventions agree)
sendto: Any = types.ExternalFunction(
    "sendto", types.intp(types.int32, types.uintp, types.uintp, types.int32, types.uintp, types.uint32)
)
recvfrom: Any = types.ExternalFunction(
    "recvfrom", types.intp(types.int32, types.uintp, types.uintp, types.int32, types.uintp, types.uintp)
)


def sockaddr(host: str, port: int) -> NDArray[np.uint8]:
    """The 16 bytes of ``struct sockaddr_in`` for an IPv4 ``host`` (dotted quad) and ``port``."""
    out = np.zeros(SOCKADDR_LEN, np.uint8)
    out[0:2] = np.frombuffer(socket.AF_INET.to_bytes(2, "little"), np.uint8)  # sa_family: host order (Linux LE)
    out[2:4] = np.frombuffer(int(port).to_bytes(2, "big"), np.uint8)
    out[4:8] = np.frombuffer(socket.inet_aton(host), np.uint8)
    return out


@numba.njit(cache=True, nogil=True)
def send_each(fds: NDArray[np.int32], data: NDArray[np.uint8], offsets: NDArray[np.int64],
              addrs: NDArray[np.uint8]) -> NDArray[np.int64]:  # fmt: skip
    """Datagram i from ``fds[i]`` to ``addrs[i]``; bytes sent per datagram, -1 on an error."""
    n = len(fds)
    sent = np.empty(n, np.int64)
    base = data.ctypes.data
    for i in range(n):
        sent[i] = sendto(fds[i], base + offsets[i], offsets[i + 1] - offsets[i], 0, addrs[i].ctypes.data,
                          SOCKADDR_LEN)  # fmt: skip
    return sent


@numba.njit(cache=True, nogil=True)
def frames_in(buf: NDArray[np.uint8], n: int) -> int:
    """MAVLink 2/1 frames in the first ``n`` bytes of ``buf`` (whole frames back to back: our fleet's datagrams)."""
    i, c = 0, 0
    while i + 2 < n:
        if buf[i] == 0xFD:
            i += 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)
        elif buf[i] == 0xFE:
            i += 8 + buf[i + 1]
        else:
            break
        c += 1
    return c


@numba.njit(cache=True, nogil=True)
def drain_count(fds: NDArray[np.int32], scratch: NDArray[np.uint8]) -> tuple[int, int]:
    """Read every waiting datagram of every fd (discarded); (datagrams, MAVLink frames in them)."""
    datagrams, frames = 0, 0
    base = scratch.ctypes.data
    for i in range(len(fds)):
        for _ in range(4096):  # bounded: a flood on one socket cannot hold the loop forever
            r = recvfrom(fds[i], base, _MAX_DATAGRAM, 0, 0, 0)
            if r < 0:
                break
            datagrams += 1
            frames += frames_in(scratch, r)
    return datagrams, frames


ATTITUDE_ID = 30
HEARTBEAT_ID = 0
_ATTITUDE_EXTRA = 39  # pymavlink's MAVLink_attitude_message.crc_extra (tests/mavlink/test_frame_scan.py checks)
_HEARTBEAT_EXTRA = 50


@numba.njit(cache=True, nogil=True)
def _x25_byte(crc: int, b: int) -> int:
    tmp = (b ^ crc) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@numba.njit(cache=True, nogil=True)
def _crc_ok(buf: NDArray[np.uint8], a: int, e: int, extra: int) -> bool:
    """CRC-16/MCRF4XX of ``buf[a:e]`` then ``extra`` against the two bytes at ``e`` (little endian)."""
    crc = 0xFFFF
    for i in range(a, e):
        crc = _x25_byte(crc, buf[i])
    crc = _x25_byte(crc, extra)
    return crc == (int(buf[e]) | (int(buf[e + 1]) << 8))


crc_ok = _crc_ok  # for the other compiled frame scans (batch_split.py)


@numba.njit(cache=True, nogil=True)
def _u32(buf: NDArray[np.uint8], p: int, length: int, off: int) -> int:
    """The little-endian uint32 at payload offset ``off``; bytes past ``length`` (cut trailing zeros) read as 0."""
    v = 0
    for k in range(4):
        if off + k < length:
            v |= int(buf[p + off + k]) << (8 * k)
    return v


@numba.njit(cache=True, nogil=True)
def scan_frames(buf: NDArray[np.uint8], n: int, v: int, t_boot: NDArray[np.int64], attitudes: NDArray[np.int64],
                custom_mode: NDArray[np.int64], base_mode: NDArray[np.int64]) -> int:  # fmt: skip
    """MAVLink 2/1 frames in ``buf[:n]`` (whole frames back to back, as :func:`frames_in` counts them); of vehicle
    ``v`` the last valid ATTITUDE's time_boot_ms into ``t_boot[v]`` (``attitudes[v]`` + 1 each) and the last valid
    HEARTBEAT's custom_mode and base_mode."""
    i, c = 0, 0
    while i + 2 < n:
        if buf[i] == 0xFD:
            if i + 10 > n:
                break
            hdr, ln = 10, int(buf[i + 1])
            mid = int(buf[i + 7]) | (int(buf[i + 8]) << 8) | (int(buf[i + 9]) << 16)
            end = i + 12 + ln + (13 if buf[i + 2] & 1 else 0)
        elif buf[i] == 0xFE:
            if i + 6 > n:
                break
            hdr, ln, mid = 6, int(buf[i + 1]), int(buf[i + 5])
            end = i + 8 + ln
        else:
            break
        c += 1
        p = i + hdr
        if p + ln + 2 <= n and (mid == ATTITUDE_ID or mid == HEARTBEAT_ID):
            if mid == ATTITUDE_ID and _crc_ok(buf, i + 1, p + ln, _ATTITUDE_EXTRA):
                t_boot[v] = _u32(buf, p, ln, 0)
                attitudes[v] += 1
            elif mid == HEARTBEAT_ID and _crc_ok(buf, i + 1, p + ln, _HEARTBEAT_EXTRA):
                custom_mode[v] = _u32(buf, p, ln, 0)
                base_mode[v] = int(buf[p + 6]) if ln > 6 else 0
        i = end
    return c


@numba.njit(cache=True, nogil=True)
def drain_scan(fds: NDArray[np.int32], vehicles: NDArray[np.int64], scratch: NDArray[np.uint8],
               t_boot: NDArray[np.int64], attitudes: NDArray[np.int64], custom_mode: NDArray[np.int64],
               base_mode: NDArray[np.int64]) -> tuple[int, int]:  # fmt: skip
    """:func:`drain_count` whose datagrams of ``fds[i]`` are also scanned for vehicle ``vehicles[i]``
    (:func:`scan_frames`); (datagrams, MAVLink frames)."""
    datagrams, frames = 0, 0
    base = scratch.ctypes.data
    for i in range(len(fds)):
        for _ in range(4096):
            r = recvfrom(fds[i], base, _MAX_DATAGRAM, 0, 0, 0)
            if r < 0:
                break
            datagrams += 1
            frames += scan_frames(scratch, r, vehicles[i], t_boot, attitudes, custom_mode, base_mode)
    return datagrams, frames


@numba.njit(cache=True, nogil=True)
def recv_many(fds: NDArray[np.int32], buf: NDArray[np.uint8], per_fd: int
              ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.uint8]]:  # fmt: skip
    """Datagrams of ``fds`` into ``buf`` (stops when less than one maximal datagram of room is left): per datagram
    (index into ``fds``, offset, length) and its 16-byte source ``sockaddr_in``."""
    cap = len(fds) * per_fd
    meta = np.empty((cap, 3), np.int64)
    src = np.empty((cap, SOCKADDR_LEN), np.uint8)
    alen = np.empty(1, np.uint32)
    base = buf.ctypes.data
    used, k = 0, 0
    for i in range(len(fds)):
        for _ in range(per_fd):
            if len(buf) - used < _MAX_DATAGRAM:
                return meta[:k, 0].copy(), meta[:k, 1].copy(), meta[:k, 2].copy(), src[:k].copy()
            alen[0] = SOCKADDR_LEN
            r = recvfrom(fds[i], base + used, _MAX_DATAGRAM, 0, src[k].ctypes.data, alen.ctypes.data)
            if r < 0:
                break
            meta[k, 0], meta[k, 1], meta[k, 2] = i, used, r
            used += r
            k += 1
    return meta[:k, 0].copy(), meta[:k, 1].copy(), meta[:k, 2].copy(), src[:k].copy()


def address(src: NDArray[np.uint8]) -> tuple[str, int]:
    """The (host, port) of a ``sockaddr_in`` as ``socket.recvfrom`` gives it."""
    return socket.inet_ntoa(src[4:8].tobytes()), int(src[2]) << 8 | int(src[3])


def scratch_buffer() -> NDArray[np.uint8]:
    """A receive buffer for :func:`drain_count` (one datagram at a time)."""
    return np.zeros(_MAX_DATAGRAM, np.uint8)
