"""The outgoing side of many links in arrays: sequence numbers, the datagram being filled, counters, the peer.

A fleet queues telemetry on hundreds of links per frame and flushes hundreds of datagrams. Per link that was Python
(``Link.queue_frames``, ``Link.flush``, ``socket.sendto``). An :class:`OutStage` holds, for each *staged* link (one
row per link; unsigned links only: a signed frame's timestamp lives in pymavlink's signing state):

- ``seq``: the link's MAVLink sequence number (the link's ``mav.seq`` reads and writes it: :class:`StagedMAVLink`);
- ``buf[row, :size[row]]``: the start of the datagram being filled, bytes queued by :meth:`OutStage.queue_runs` in
  one compiled call for many links; whatever the link queues itself afterwards (``Link.queue``, a run that does
  not fit) goes to its own list behind these bytes (``py[row]`` set), so the order is the order of queueing;
- ``muted``: ``Link.muted`` mirrored (the stream queue drops such a link's rows without a Python call per link);
- ``frames_out``, ``datagrams_out``, ``send_errors``: counters folded into ``link.stats`` when it is read;
- ``fd``, ``addr``: the socket and the one peer to send to (``single``: the link has at most one remote, else it
  sends to each of its remotes as before); ``plain``: no fault model and no tlog (those see every datagram in
  Python).

:meth:`OutStage.flush_rows` sends the datagrams of the given rows, in their order: those that are only staged bytes
of a plain single-peer link with libc ``sendto`` in one compiled loop per run of them (adapters/mavlink/batch_udp.py),
each other one by its link's own ``flush`` (stage bytes + its list, exactly as before), so that even datagrams of
different links to one port (the GCS port of a block) arrive in the order they did. A datagram holds the
same frames, in the same order and with the same boundaries as with ``Link.queue_frames`` per link
(tests/mavlink/test_link_out.py, and the two-encoder byte-identity tests).
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_udp import SOCKADDR_LEN, sendto, sockaddr

__all__ = ["MAX_DATAGRAM", "OutStage", "StagedMAVLink"]

MAX_DATAGRAM = 1400  # bytes (link.py imports it from here)
I64 = NDArray[np.int64]


class StagedMAVLink(mavlink.MAVLink):  # type: ignore[misc]
    """pymavlink's MAVLink whose ``seq`` lives in an array (its own one-element array until staged)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._seqs: I64 = np.zeros(1, np.int64)
        self._row = 0
        super().__init__(*args, **kwargs)

    @property
    def seq(self) -> int:
        return int(self._seqs[self._row])

    @seq.setter
    def seq(self, value: int) -> None:
        self._seqs[self._row] = value

    def stage(self, seqs: I64, row: int) -> None:
        seqs[row] = self._seqs[self._row]
        self._seqs, self._row = seqs, row


@numba.njit(cache=True, nogil=True)
def _stage(buf: NDArray[np.uint8], size: I64, seq: I64, frames: I64, rows: I64, data: NDArray[np.uint8],
           offsets: I64, first: I64, last: I64) -> None:  # fmt: skip
    for g in range(len(rows)):
        r = rows[g]
        a, e = offsets[first[g]], offsets[last[g]]
        s = size[r]
        for k in range(e - a):
            buf[r, s + k] = data[a + k]
        size[r] = s + e - a
        n = last[g] - first[g]
        seq[r] = (seq[r] + n) & 0xFF
        frames[r] += n


@numba.njit(cache=True, nogil=True)
def _send(buf: NDArray[np.uint8], size: I64, fd: NDArray[np.int32], addr: NDArray[np.uint8], rows: I64,
          datagrams: I64, errors: I64) -> None:  # fmt: skip
    for r in rows:
        if sendto(fd[r], buf[r].ctypes.data, size[r], 0, addr[r].ctypes.data, SOCKADDR_LEN) >= 0:
            datagrams[r] += 1
        else:
            errors[r] += 1
        size[r] = 0


class OutStage:
    """The staged outgoing state of ``n`` links (see the module doc); rows are given out by :meth:`add`."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.buf = np.zeros((n, MAX_DATAGRAM), np.uint8)
        self.size = np.zeros(n, np.int64)
        self.seq = np.zeros(n, np.int64)
        self.frames_out = np.zeros(n, np.int64)
        self.datagrams_out = np.zeros(n, np.int64)
        self.send_errors = np.zeros(n, np.int64)
        self.py = np.zeros(n, bool)  # the link queued bytes of its own behind the staged ones
        self.muted = np.zeros(n, bool)  # Link.muted
        self.plain = np.zeros(n, bool)
        self.single = np.zeros(n, bool)
        self.fd = np.full(n, -1, np.int32)
        self.addr = np.zeros((n, SOCKADDR_LEN), np.uint8)
        self._next = 0

    def add(self, mav: StagedMAVLink, sock: socket.socket) -> int:
        """A row for the link of ``mav`` and ``sock``; its seq moves into the stage."""
        row = self._next
        self._next += 1
        mav.stage(self.seq, row)
        self.fd[row] = sock.fileno()
        return row

    def set_peer(self, row: int, peer: tuple[str, int] | None) -> None:
        """The one address the link sends to, or None when it sends to several (its own flush does)."""
        self.single[row] = peer is not None
        if peer is not None:
            self.addr[row] = sockaddr(socket.gethostbyname(peer[0]), peer[1])

    def fits(self, rows: I64, lengths: I64) -> NDArray[np.bool_]:
        """Which runs of ``lengths`` bytes can be staged on ``rows`` (-1: not a staged link) as one append."""
        ok = rows >= 0
        r = np.where(ok, rows, 0)
        return ok & ~self.py[r] & (self.size[r] + lengths <= MAX_DATAGRAM)

    def queue_runs(self, rows: I64, data: NDArray[np.uint8], offsets: I64, first: I64, last: I64) -> None:
        """Frames ``first[g]`` .. ``last[g] - 1`` of ``data`` (frame i is ``data[offsets[i]:offsets[i + 1]]``)
        appended to row ``rows[g]``'s datagram (each must fit: :meth:`fits`); seq + n, frames out + n."""
        _stage(self.buf, self.size, self.seq, self.frames_out, rows, data, offsets, first, last)

    def flush_rows(self, rows: I64, flush: Callable[[int], None]) -> None:
        """Send the datagrams of ``rows``, in that order: those that are staged bytes only, of a plain single-peer
        link, by one compiled loop per run of them; for each of the others ``flush(row)`` (its link's own flush:
        bytes of its own behind, several remotes, a fault model, a tlog)."""
        pending = rows[(self.size[rows] > 0) | self.py[rows]]
        theirs = np.flatnonzero(~(self.plain[pending] & self.single[pending] & ~self.py[pending]))
        start = 0
        for j in theirs.tolist():
            if j > start:
                self._send(pending[start:j])
            flush(int(pending[j]))
            start = j + 1
        if start < len(pending):
            self._send(pending[start:])

    def _send(self, rows: I64) -> None:
        _send(self.buf, self.size, self.fd, self.addr, rows, self.datagrams_out, self.send_errors)

    def take(self, row: int) -> bytes:
        """The staged bytes of ``row`` (emptied): the start of the datagram its link sends now."""
        s = int(self.size[row])
        self.size[row] = 0
        return self.buf[row, :s].tobytes()
