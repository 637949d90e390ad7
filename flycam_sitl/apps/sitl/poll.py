"""The fleet's receive side: one selector over every socket, the ready sockets read by one compiled loop.

``Fleet._poll`` waits on the selector; the sockets it reports ready are read by ``batch_udp.recv_many`` (libc
``recvfrom`` in numba, up to ``MAX_DATAGRAMS_PER_POLL`` per socket and event, as ``Link.receive`` reads them), then
each link handles its datagrams in the order they came (``Link.received``: the fault model, the batched inbound
path or pymavlink, exactly as after a ``recvfrom``; the hot frames of every datagram found by one compiled pass,
adapters/mavlink/batch_split.py) and is flushed if that queued an answer (``Link.has_unstaged``:
the staged telemetry a link holds waits for its frame of the flush plan, apps/sitl/flush.py); fewer than ``FEW``
ready sockets are read by ``Link.receive`` as before (small fleets). What a socket holds
beyond the datagrams read stays for the next poll (the selector is level-triggered).
"""

from __future__ import annotations

import selectors
import time

import numpy as np

from flycam_sitl.adapters.mavlink import batch_split
from flycam_sitl.adapters.mavlink.batch_decode import Frame
from flycam_sitl.adapters.mavlink.batch_split import split_datagrams
from flycam_sitl.adapters.mavlink.batch_udp import address, recv_many
from flycam_sitl.adapters.mavlink.link import MAX_DATAGRAMS_PER_POLL, Address

BUFFER = 1 << 20  # bytes read per poll at most (then the next poll goes on)
FEW = 8  # ready sockets below which each is read by Link.receive (the compiled call's fixed cost is ~10-20 us)
MAX_ADDRESSES = 4096  # cached source addresses (bytes of a sockaddr -> (host, port))


class Poller:
    """Reads the ready sockets of ``selector`` (registered with ``(link, handler)`` as data)."""

    def __init__(self, selector: selectors.BaseSelector) -> None:
        self.selector = selector
        self.buf = np.empty(BUFFER, np.uint8)
        self._addresses: dict[bytes, Address] = {}
        batch_split.warm_up()

    def poll(self, timeout: float) -> None:
        events = self.selector.select(timeout)
        if not events:
            return
        now = time.monotonic()
        if len(events) < FEW:
            for key, _ in events:
                link, handler = key.data
                link.receive(handler, now)
                if link.has_unstaged():
                    link.flush()
            return
        fds = np.fromiter((key.fd for key, _ in events), np.int32, len(events))
        idx, start, length, src = recv_many(fds, self.buf, MAX_DATAGRAMS_PER_POLL)
        raw = self.buf[: int(start[-1] + length[-1])].tobytes() if len(idx) else b""
        per: list[list[tuple[bytes, Address]]] = [[] for _ in events]
        hot: list[list[list[Frame] | None]] = [[] for _ in events]
        split = split_datagrams(self.buf, start, length)  # the hot frames of every datagram, one compiled pass
        addresses = self._addresses
        if len(addresses) > MAX_ADDRESSES:
            addresses.clear()
        sources, w = src.tobytes(), src.shape[1]  # the sockaddrs as one bytes object: a slice per datagram
        for k, (i, a, n) in enumerate(zip(idx.tolist(), start.tolist(), length.tolist(), strict=True)):
            sa = sources[k * w : (k + 1) * w]
            addr = addresses.get(sa)
            if addr is None:
                addr = addresses[sa] = address(src[k])
            per[i].append((raw[a : a + n], addr))
            hot[i].append(split[k])
        for (key, _), datagrams, frames in zip(events, per, hot, strict=True):
            link, handler = key.data
            if datagrams:
                link.received(datagrams, handler, now, frames)
            if link.has_unstaged():
                link.flush()
