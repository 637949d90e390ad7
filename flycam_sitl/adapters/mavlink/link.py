"""One UDP MAVLink 2 link of one vehicle: non-blocking socket, pymavlink encoder/decoder, batched sends.

A link sends from a fixed local port to a default remote (the client's listening port) until a client speaks; from
then on it answers every address that sent it a valid MAVLink frame in the last ``REMOTE_TTL`` seconds (at most
``MAX_REMOTES``), as PX4 does with the address a client replies from. A ``fixed_peer`` link (ArduCopter's
``--serial0 udpclient``) keeps sending to the default remote whoever speaks, and answers the other speakers too.
Outgoing frames of one loop iteration are
concatenated into datagrams of at most ``MAX_DATAGRAM`` bytes (MAVLink parsers in MAVSDK, pymavlink and MAVProxy
read several frames per datagram) so that the per-message cost is a pymavlink pack, not a system call.

With ``faults`` (adapters/mavlink/link_faults.py) every datagram sent and received passes the seeded fault model on
the link's ``clock``; held datagrams go out (or are handled) at the first :meth:`Link.pump` after they are due. The
tlog records what the vehicle sent (before the faults) and what it received (after them).

With a ``fast`` sink (the SITL fleet's batched inbound path, apps/sitl/inbound.py) a datagram made only of valid
unsigned frames of the hot kinds (adapters/mavlink/batch_decode.py: setpoints, attitude targets, heartbeats) is
handed to the sink, which decodes and applies the frames of many datagrams at once; every other datagram first
makes the sink apply what it holds and then goes through pymavlink as before (bad frames counted, signatures
checked). Counters, tlog and remotes are kept the same either way.

An unsigned link can be attached to an ``OutStage`` (adapters/mavlink/link_out.py, the SITL fleet's): its sequence
number, the start of the datagram being filled, its out-counters, its muted flag and its one peer then live in the
stage's arrays, so that a fleet stages many links' telemetry and sends their due datagrams in compiled loops; what the
link queues itself goes behind the staged bytes, and :meth:`Link.flush` sends both as one datagram, as before.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.batch_decode import Frame, split_frames
from flycam_sitl.adapters.mavlink.link_faults import LinkFaults
from flycam_sitl.adapters.mavlink.link_out import MAX_DATAGRAM, OutStage, StagedMAVLink
from flycam_sitl.adapters.mavlink.link_parts import Address, FastSink, Handler, LinkStats
from flycam_sitl.adapters.mavlink.signing import SigningConfig
from flycam_sitl.adapters.mavlink.tlog import TlogWriter

__all__ = ["MAX_DATAGRAM", "MAX_REMOTES", "REMOTE_TTL", "FastSink", "Handler", "Link", "LinkStats"]
# MAX_DATAGRAM (link_out.py): 1400 bytes; MAVSDK's UDP receive buffer is 2 kB
REMOTE_TTL = 10.0  # s (wall) a replying client stays a remote without sending anything
MAX_REMOTES = 4
MAX_DATAGRAMS_PER_POLL = 64  # per socket and readiness event: a flood on one link cannot starve the others

class Link:
    """A vehicle's UDP MAVLink link (API/offboard or GCS)."""

    def __init__(
        self,
        name: str,
        sysid: int,
        bind: str,
        local_port: int,
        remote: Address,
        signing: SigningConfig | None = None,
        tlog: TlogWriter | None = None,
        compid: int = 1,
        faults: LinkFaults | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.name = name
        self.sysid = sysid
        self.local_port = local_port
        self.default_remote: Address = remote
        self.remotes: dict[Address, float] = {}
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 18)
        self.sock.setblocking(False)
        try:
            self.sock.bind((bind, local_port))
        except OSError:
            self.sock.close()
            raise
        self.mav = StagedMAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.signing = signing
        if signing is not None:
            signing.apply(self.mav)
        self.tlog = tlog
        self._stats = LinkStats()
        self._out: list[bytes] = []
        self._out_len = 0
        self._stage: OutStage | None = None  # the fleet's staged outgoing arrays (link_out.py), if attached
        self._row = -1
        self._faults = faults
        self.clock = clock
        self._muted = False  # an injected MAVLink-signal failure: the vehicle sends nothing
        self.fast: FastSink | None = None  # the batched inbound path (unsigned links only)
        self._fixed_peer = False

    @property
    def fixed_peer(self) -> bool:
        """Always send to the default remote (ArduCopter's UDP client serial), plus any client that spoke."""
        return self._fixed_peer

    @fixed_peer.setter
    def fixed_peer(self, on: bool) -> None:
        self._fixed_peer = on
        self._peer_changed()

    def _targets(self) -> list[Address]:
        if self._fixed_peer:
            return [self.default_remote, *(r for r in self.remotes if r != self.default_remote)]
        return list(self.remotes) if self.remotes else [self.default_remote]

    @property
    def faults(self) -> LinkFaults | None:
        return self._faults

    @faults.setter
    def faults(self, faults: LinkFaults | None) -> None:
        self._faults = faults
        if self._stage is not None:
            self._stage.plain[self._row] = faults is None and self.tlog is None

    @property
    def muted(self) -> bool:
        """An injected MAVLink-signal failure: the link sends nothing (queued frames are dropped)."""
        return self._muted

    @muted.setter
    def muted(self, on: bool) -> None:
        self._muted = on
        if self._stage is not None:
            self._stage.muted[self._row] = on

    @property
    def stats(self) -> LinkStats:
        """The counters (those of the staged sends folded in)."""
        st, r = self._stage, self._row
        if st is not None:
            self._stats.frames_out += int(st.frames_out[r])
            self._stats.datagrams_out += int(st.datagrams_out[r])
            self._stats.send_errors += int(st.send_errors[r])
            st.frames_out[r] = st.datagrams_out[r] = st.send_errors[r] = 0
        return self._stats

    def attach(self, stage: OutStage) -> int:
        """Keep this link's seq, datagram being filled and out-counters in ``stage`` (unsigned links only); its row,
        or -1 when signed (pymavlink keeps a signed link's state)."""
        if self.signing is not None or self._stage is not None:
            return self._row
        self.flush()
        self._stage, self._row = stage, stage.add(self.mav, self.sock)
        self.faults = self._faults
        self.muted = self._muted
        self._peer_changed()
        return self._row

    def _peer_changed(self) -> None:
        if self._stage is not None:
            targets = self._targets()
            self._stage.set_peer(self._row, targets[0] if len(targets) == 1 else None)

    def _pending_len(self) -> int:
        st = self._stage
        return self._out_len if st is None else self._out_len + int(st.size[self._row])

    def _keep(self, buf: bytes, n: int) -> None:
        self._out.append(buf)
        self._out_len += n
        if self._stage is not None:
            self._stage.py[self._row] = True

    # ---------------------------------------------------------------- sending
    def queue(self, msg: mavlink.MAVLink_message) -> None:
        """Pack ``msg`` (sequence number, signature) and queue it for the next flush (dropped while ``muted``)."""
        if self._muted:
            return
        mav = self.mav
        buf = msg.pack(mav)  # signed: advances mav.signing.timestamp
        mav.seq = (mav.seq + 1) & 0xFF
        self._append(buf)

    def queue_frame(self, buf: bytes) -> None:
        """Queue a frame packed elsewhere (adapters/mavlink/batch_encode.py) with this link's current sequence number
        and, signed, signing timestamp; advances both as :meth:`queue` does (dropped while ``muted``)."""
        if self._muted:
            return
        mav = self.mav
        mav.seq = (mav.seq + 1) & 0xFF
        if mav.signing.sign_outgoing:
            mav.signing.timestamp += 1
        self._append(buf)

    def queue_frames(self, data: bytes, offsets: Sequence[int], first: int, last: int) -> None:
        """Queue frames ``first`` .. ``last - 1`` of a buffer of frames packed elsewhere, back to back (frame i is
        ``data[offsets[i]:offsets[i + 1]]``, numbered from this link's current seq and signing timestamp): the same
        as :meth:`queue_frame` for each in turn, datagram boundaries included, in one call when they fit the
        datagram being filled."""
        if self._muted:
            return
        n = last - first
        mav = self.mav
        mav.seq = (mav.seq + n) & 0xFF
        if mav.signing.sign_outgoing:
            mav.signing.timestamp += n
        a, e = offsets[first], offsets[last]
        if self._pending_len() + e - a <= MAX_DATAGRAM:
            self._keep(data[a:e], e - a)
            self._stats.frames_out += n
            return
        for i in range(first, last):
            self._append(data[offsets[i] : offsets[i + 1]])

    def _append(self, buf: bytes) -> None:
        n = len(buf)
        if self._pending_len() + n > MAX_DATAGRAM:
            self.flush()
        self._keep(buf, n)
        self._stats.frames_out += 1

    def has_pending(self) -> bool:
        """Frames are queued and not yet sent."""
        return bool(self._out) or (self._stage is not None and bool(self._stage.size[self._row]))

    def has_unstaged(self) -> bool:
        """Frames are queued outside the stage: what the link queued itself (command answers, a run of telemetry that
        did not fit), or anything queued on a link without a stage. A staged link holding only staged telemetry waits
        for its turn in the fleet's flush plan (apps/sitl/flush.py)."""
        return bool(self._out)

    def flush(self) -> None:
        st = self._stage
        if st is None:
            if not self._out:
                return
            data = b"".join(self._out)
        else:
            if not self._out and not st.size[self._row]:
                return
            data = st.take(self._row) + b"".join(self._out)
            st.py[self._row] = False
        self._out.clear()
        self._out_len = 0
        if self.tlog is not None:
            self.tlog.write_frames(data)
        if self.faults is None:
            self._sendto(data)
            return
        for out, _ in self.faults.outgoing.push(data, self.clock(), None):
            self._sendto(out)

    def _sendto(self, data: bytes) -> None:
        for addr in self._targets():
            try:
                self.sock.sendto(data, addr)
                self._stats.datagrams_out += 1
            except OSError:  # ECONNREFUSED from an earlier ICMP, ENOBUFS, ...: UDP is best effort
                self._stats.send_errors += 1

    def pump(self, handle: Handler, now_wall: float | None = None) -> int:
        """Send and handle the held datagrams of the fault model that are due; returns the frames handled."""
        if self.faults is None:
            return 0
        t = self.clock()
        for out, _ in self.faults.outgoing.due(t):
            self._sendto(out)
        now = time.monotonic() if now_wall is None else now_wall
        frames = 0
        for data, addr in self.faults.incoming.due(t):
            frames += self._deliver(data, addr, handle, now)
        self._stats.frames_in += frames
        if self.fast is not None:
            self.fast.flush()
        return frames

    # -------------------------------------------------------------- receiving
    def receive(self, handle: Handler, now_wall: float | None = None) -> int:
        """Read pending datagrams, decode them and call ``handle(msg)`` for every valid frame. Returns frames."""
        now = time.monotonic() if now_wall is None else now_wall
        frames = 0
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable reported on this socket: ignore
                continue
            frames += self._datagram(data, addr, handle, now)
        self._stats.frames_in += frames
        return frames

    def received(self, datagrams: Sequence[tuple[bytes, Address]], handle: Handler, now_wall: float,
                 hot: Sequence[list[Frame] | None] | None = None) -> int:  # fmt: skip
        """Handle datagrams read from this link's socket elsewhere (batch_udp.recv_many), in their order, as
        :meth:`receive` handles what it reads; returns the frames handled. ``hot``: per datagram what
        ``split_frames`` returns for it, found for many datagrams at once (batch_split.split_datagrams)."""
        frames = 0
        stats = self._stats
        fast, remotes = self.fast, self.remotes
        for j, (data, addr) in enumerate(datagrams):
            if self.faults is not None:  # the fault model may hold, drop or reorder: each split as it is delivered
                frames += self._datagram(data, addr, handle, now_wall)
                continue
            stats.datagrams_in += 1  # _datagram's common case without its call (a handler may set a fault model)
            if hot is None:
                frames += self._deliver(data, addr, handle, now_wall)
                continue
            frames_j = hot[j]
            if frames_j is not None and fast is not None and self.tlog is None:  # _deliver's hot case, inline
                fast.take(self, data, frames_j, handle)
                if addr in remotes:
                    remotes[addr] = now_wall
                else:
                    self._add_remote(addr, now_wall)
                frames += len(frames_j)
            else:
                frames += self._deliver(data, addr, handle, now_wall, frames_j, False)
        stats.frames_in += frames
        return frames

    def _datagram(self, data: bytes, addr: Address, handle: Handler, now: float) -> int:
        self._stats.datagrams_in += 1
        if self.faults is None:
            return self._deliver(data, addr, handle, now)
        frames = 0
        for held, src in self.faults.incoming.push(data, self.clock(), addr):
            frames += self._deliver(held, src, handle, now)
        return frames

    def _deliver(self, data: bytes, addr: Address, handle: Handler, now: float, hot: list[Frame] | None = None,
                 split: bool = True) -> int:  # fmt: skip
        """Parse one datagram and handle its valid frames (or hand them to the fast sink); returns how many.
        ``split`` False: ``hot`` is already what ``split_frames(data)`` returns."""
        if self.fast is not None:
            if split:
                hot = split_frames(data)
            if hot is not None:
                if self.tlog is not None:
                    self.tlog.write_frames(data)
                self.fast.take(self, data, hot, handle)
                self._add_remote(addr, now)
                return len(hot)
            self.fast.flush()  # what the sink holds is applied before this datagram's messages
        mav = self.mav
        # one datagram is one parse: a truncated frame must not glue onto the next sender's datagram
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - hostile bytes must never take the vehicle down
            self._stats.bad_frames += 1
            return 0
        frames = 0
        for msg in msgs:
            if isinstance(msg, mavlink.MAVLink_bad_data) or isinstance(msg, mavlink.MAVLink_unknown):
                self._stats.bad_frames += 1
                if getattr(msg, "reason", "") == "Invalid signature":
                    self._stats.bad_signature += 1
                continue
            frames += 1
            if self.tlog is not None:
                self.tlog.write_frames(msg.get_msgbuf())
            try:
                handle(msg)
            except Exception:  # noqa: BLE001 - a handler bug on one message never stops the vehicle
                self._stats.bad_frames += 1
        if frames:
            self._add_remote(addr, now)
        return frames

    def _add_remote(self, addr: Address, now: float) -> None:
        remotes = self.remotes
        if addr in remotes:
            remotes[addr] = now
            return
        if len(remotes) >= MAX_REMOTES:
            oldest = min(remotes, key=remotes.__getitem__)
            del remotes[oldest]
        remotes[addr] = now
        self._peer_changed()

    def expire_remotes(self, now_wall: float) -> None:
        if self.remotes:
            for addr, seen in list(self.remotes.items()):
                if now_wall - seen > REMOTE_TTL:
                    del self.remotes[addr]
                    self._peer_changed()

    def close(self) -> None:
        self.flush()
        self.sock.close()
