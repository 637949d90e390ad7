"""The hot frames of many datagrams in one compiled pass: ``batch_decode.split_frames`` for a whole poll.

The fleet's receive side (apps/sitl/poll.py) reads the datagrams of every ready socket into one buffer
(``batch_udp.recv_many``); :func:`split_datagrams` then gives, per datagram, what ``split_frames`` gives for its
bytes: its frames when every byte belongs to a valid unsigned MAVLink 2 or 1 frame of the hot kinds (the same checks:
magic, no incompatibility flags, a length ending exactly on the next frame or the end of the datagram, the
CRC-16/MCRF4XX with the message's CRC_EXTRA), else None (the datagram goes to pymavlink). One numba loop does the
byte work that ``split_frames`` does in Python per datagram (tests/mavlink/test_batch_split.py compares the two on
random, truncated, v1, signed, corrupted and concatenated datagrams).
"""

from __future__ import annotations

from collections.abc import Mapping

import numba
import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.mavlink.batch_decode import _EXTRA, _HEADER_V1, _HEADER_V2, _STX_V1, _STX_V2, Frame
from flycam_sitl.adapters.mavlink.batch_udp import crc_ok

__all__ = ["split_datagrams"]

I64 = NDArray[np.int64]
_MIN_FRAME = _HEADER_V1 + 2  # bytes of the shortest frame (MAVLink 1, empty payload)


@numba.njit(cache=True, nogil=True)
def _split(buf: NDArray[np.uint8], start: I64, length: I64, ids: I64, extras: I64) -> tuple[I64, I64]:
    """Per datagram ``buf[start[d]:start[d] + length[d]]`` its count of frames (0: not all hot and valid), and the
    frames back to back as rows (msg_id, start, end, payload) relative to their datagram."""
    nd = len(start)
    count = np.zeros(nd, np.int64)
    cap = 0
    for d in range(nd):
        cap += length[d] // _MIN_FRAME + 1
    out = np.empty((cap, 4), np.int64)
    k = 0
    for d in range(nd):
        a = start[d]
        n = a + length[d]
        i = a
        k0 = k
        ok = True
        while i < n:
            if n - i < 3:
                ok = False
                break
            magic = int(buf[i])
            size = int(buf[i + 1])
            if magic == _STX_V2:
                if buf[i + 2] != 0 or n - i < _HEADER_V2:  # incompatibility flags: signed (or unknown)
                    ok = False
                    break
                msg_id = int(buf[i + 7]) | (int(buf[i + 8]) << 8) | (int(buf[i + 9]) << 16)
                header = _HEADER_V2
            elif magic == _STX_V1:
                if n - i < _HEADER_V1:
                    ok = False
                    break
                msg_id = int(buf[i + 5])
                header = _HEADER_V1
            else:
                ok = False
                break
            end = i + header + size + 2
            if end > n:
                ok = False
                break
            extra = -1
            for j in range(len(ids)):
                if ids[j] == msg_id:
                    extra = extras[j]
            if extra < 0 or not crc_ok(buf, i + 1, end - 2, extra):
                ok = False
                break
            out[k, 0] = msg_id
            out[k, 1] = i - a
            out[k, 2] = end - a
            out[k, 3] = i + header - a
            k += 1
            i = end
        if ok and k > k0:
            count[d] = k - k0
        else:
            k = k0
    return count, out[:k].copy()


def _tables(extras: Mapping[int, bytes]) -> tuple[I64, I64]:
    ids = np.array(sorted(extras), np.int64)
    return ids, np.array([extras[int(m)][0] for m in ids], np.int64)


_HOT = _tables(_EXTRA)


def split_datagrams(buf: NDArray[np.uint8], start: I64, length: I64) -> list[list[Frame] | None]:
    """Per datagram ``buf[start[d]:start[d] + length[d]]`` what ``batch_decode.split_frames`` returns for its bytes
    (the vehicle's hot kinds)."""
    count, rows = _split(buf, start, length, *_HOT)
    flat = rows.tolist()
    out: list[list[Frame] | None] = []
    k = 0
    for c in count.tolist():
        if c == 1:
            out.append([Frame(*flat[k])])
        elif c:
            out.append([Frame(*r) for r in flat[k : k + c]])
        else:
            out.append(None)
        k += c
    return out


def warm_up() -> None:
    """Load the compiled kernel (numba cache) now, not in the first poll of the real-time loop."""
    _split(np.zeros(1, np.uint8), np.zeros(1, np.int64), np.ones(1, np.int64), *_HOT)
