"""The staged outgoing arrays (adapters/mavlink/link_out.py) and libc UDP calls (batch_udp.py) against Link's own
path: the same datagrams (bytes, order, boundaries), sequence numbers and counters, over real loopback sockets."""

from __future__ import annotations

import socket

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_udp import drain_count, scratch_buffer, send_each, sockaddr
from flycam_sitl.adapters.mavlink.link import MAX_DATAGRAM, Link
from flycam_sitl.adapters.mavlink.link_faults import LinkFaults, LinkFaultSpec
from flycam_sitl.adapters.mavlink.link_out import OutStage
from flycam_sitl.adapters.ports import free_udp_block


def _rx() -> socket.socket:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    return rx


def _drain(rx: socket.socket) -> list[bytes]:
    out: list[bytes] = []
    while (got := _recv(rx)) is not None:
        out.append(got)
    return out


def _recv(rx: socket.socket) -> bytes | None:
    try:
        return rx.recv(65535)
    except BlockingIOError:
        return None


def _frames(seq0: int, k0: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    mav = mavlink.MAVLink(None, 7, 1)
    out = []
    for k in range(n):
        mav.seq = (seq0 + k) & 0xFF
        out.append(mavlink.MAVLink_attitude_message(k0 + k, 0.1 * k, 0.2, 0.3, 0.4, 0.5, 0.6).pack(mav))
    return np.frombuffer(b"".join(out), np.uint8), np.cumsum([0] + [len(f) for f in out]).astype(np.int64)


def _script(link: Link, stage: OutStage | None, row: int) -> None:
    """Runs of telemetry (some past the datagram limit), a message of the link's own in between, flushes."""
    for step, (n, own) in enumerate([(3, False), (5, True), (30, False), (2, False), (40, False), (1, True)]):
        data, offsets = _frames(link.mav.seq, 100 * step, n)
        if own:
            link.queue(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
            data, offsets = _frames(link.mav.seq, 100 * step, n)
        first, last = np.array([0]), np.array([n])
        if stage is not None and stage.fits(np.array([row]), offsets[last] - offsets[first])[0]:
            stage.queue_runs(np.array([row]), data, offsets, first, last)
        else:
            link.queue_frames(data.tobytes(), offsets.tolist(), 0, n)
        if step % 2:
            if stage is not None:
                stage.flush_rows(np.array([row]), lambda r: link.flush())
            else:
                link.flush()
    link.flush()


def test_staged_links_send_what_their_own_flush_sends() -> None:
    rx = _rx()
    base = free_udp_block(2)
    one = Link("own", 7, "127.0.0.1", base, rx.getsockname())
    many = Link("staged", 7, "127.0.0.1", base + 1, rx.getsockname())
    stage = OutStage(1)
    try:
        row = many.attach(stage)
        assert row == 0 and stage.plain[0] and stage.single[0]
        got = []
        for link, st in ((one, None), (many, stage)):
            _script(link, st, row)
            got.append(_drain(rx))
        assert got[0] == got[1] and len(got[0]) >= 4 and max(len(d) for d in got[0]) <= MAX_DATAGRAM
        assert one.mav.seq == many.mav.seq == 83 and int(stage.seq[0]) == 83
        assert one.stats.frames_out == many.stats.frames_out == 83
        assert one.stats.datagrams_out == many.stats.datagrams_out == len(got[0])
        assert not many.has_pending() and stage.frames_out[0] == 0  # folded into stats when read
    finally:
        for link in (one, many):
            link.close()
        rx.close()


def test_a_second_remote_or_a_fault_model_sends_through_the_link() -> None:
    rx, rx2 = _rx(), _rx()
    link = Link("staged", 7, "127.0.0.1", free_udp_block(1), rx.getsockname())
    stage = OutStage(1)
    try:
        link.attach(stage)
        link._add_remote(rx.getsockname(), 0.0)
        link._add_remote(rx2.getsockname(), 0.0)
        assert not stage.single[0]  # two remotes: the link's own flush sends to each
        data, offsets = _frames(0, 0, 3)
        stage.queue_runs(np.array([0]), data, offsets, np.array([0]), np.array([3]))
        flushed: list[int] = []
        stage.flush_rows(np.array([0]), lambda r: (flushed.append(r), link.flush()))  # type: ignore[func-returns-value]
        assert flushed == [0] and _drain(rx) == _drain(rx2) == [data.tobytes()]
        link.expire_remotes(1e9)
        assert stage.single[0]  # back to the default remote alone
        link.faults = LinkFaults(LinkFaultSpec(loss_pct=10.0), 1)
        assert not stage.plain[0]
        link.faults = None
        assert stage.plain[0]
    finally:
        link.close()
        rx.close()
        rx2.close()


def test_signed_links_are_not_staged() -> None:
    from flycam_sitl.adapters.mavlink.signing import SigningConfig

    rx = _rx()
    link = Link("signed", 7, "127.0.0.1", free_udp_block(1), rx.getsockname(), SigningConfig(bytes(range(32))))
    try:
        assert link.attach(OutStage(1)) == -1
    finally:
        link.close()
        rx.close()


def test_libc_send_and_drain_count_frames() -> None:
    rx, tx = _rx(), _rx()
    try:
        data, offsets = _frames(0, 0, 5)
        fds = np.full(2, tx.fileno(), np.int32)
        addr = np.stack([sockaddr(*rx.getsockname())] * 2)
        sent = send_each(fds, data, np.array([0, int(offsets[2]), int(offsets[5])]), addr)
        assert sent.tolist() == [int(offsets[2]), int(offsets[5] - offsets[2])]
        assert drain_count(np.array([rx.fileno()], np.int32), scratch_buffer()) == (2, 5)
        assert drain_count(np.array([rx.fileno()], np.int32), scratch_buffer()) == (0, 0)
        closed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        fd = closed.fileno()
        closed.close()
        assert send_each(np.array([fd], np.int32), data, offsets[:2], addr[:1]).tolist() == [-1]  # an error, no raise
    finally:
        rx.close()
        tx.close()


def test_recv_many_reads_each_socket_in_order_with_its_source() -> None:
    from flycam_sitl.adapters.mavlink.batch_udp import address, recv_many

    a, b, tx = _rx(), _rx(), _rx()
    try:
        for k in range(5):
            tx.sendto(bytes([k]) * (k + 1), a.getsockname())
        tx.sendto(b"b0", b.getsockname())
        buf = np.empty(1 << 18, np.uint8)
        idx, start, length, src = recv_many(np.array([a.fileno(), b.fileno()], np.int32), buf, 3)
        assert idx.tolist() == [0, 0, 0, 1]  # at most 3 per socket and call: the rest waits for the next
        got = [buf[s : s + n].tobytes() for s, n in zip(start.tolist(), length.tolist(), strict=True)]
        assert got == [b"\x00", b"\x01\x01", b"\x02\x02\x02", b"b0"]
        assert {address(s) for s in src} == {tx.getsockname()}
        idx, start, length, _ = recv_many(np.array([a.fileno(), b.fileno()], np.int32), buf, 3)
        assert idx.tolist() == [0, 0] and length.tolist() == [4, 5]
        small = np.empty(1000, np.uint8)  # less room than one maximal datagram: reads nothing, loses nothing
        tx.sendto(b"x", a.getsockname())
        assert len(recv_many(np.array([a.fileno()], np.int32), small, 3)[0]) == 0
        assert a.recv(10) == b"x"
    finally:
        for s in (a, b, tx):
            s.close()
