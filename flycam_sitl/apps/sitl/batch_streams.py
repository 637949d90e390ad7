"""The fleet's due telemetry onto its links: the periodic streams batch-encoded, the rest through pymavlink.

``Fleet.step_frame`` hands the (vehicle, link, stream) rows the StreamTable says are due to :meth:`StreamQueue.queue`.
With the batched encoder (``FleetConfig.telemetry_encoder``, default) every stream of
adapters/mavlink/telemetry_arrays.BATCHED that is due on at least ``MIN_BATCH`` rows is built for all of them in one
``batch_encode.encode`` call, straight from the snapshot's arrays; the frames then go to their links with
``Link.queue_frame`` in the rows' original order, interleaved with the pymavlink-built messages (HEARTBEAT,
SYS_STATUS, MISSION_CURRENT, ... read per-vehicle Python state). Each row's sequence number and signing timestamp is
its link's current one plus the rows queued on that link before it in this frame, so sequence numbers, signatures,
frame order, datagram boundaries and the link fault models see exactly what the pymavlink path produces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from flycam_sitl.adapters.mavlink.batch_encode import Signing, encode
from flycam_sitl.adapters.mavlink.link import Link
from flycam_sitl.adapters.mavlink.telemetry import BUILDERS, NAMES, Snapshot
from flycam_sitl.adapters.mavlink.telemetry_arrays import BATCHED, rows
from flycam_sitl.apps.sitl.config import TelemetryEncoder

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.fleet import Fleet

# rows of one stream below which pymavlink is cheaper than a batched call (~25-40 us a call; docs/mavlink.md)
MIN_BATCH = 8
KINDS = {NAMES.index(name): spec for name, spec in BATCHED.items()}


@dataclass
class _Batch:
    """The due rows of one batched stream in one frame."""

    index: list[int] = field(default_factory=list)  # position in the frame's row list
    ids: list[tuple[int, int, int, int, int, int]] = field(default_factory=list)  # b, seq, sysid, compid, link, ts
    boot: list[float] = field(default_factory=list)
    keys: list[bytes | None] = field(default_factory=list)


class StreamQueue:
    """Queues a frame's due telemetry on the fleet's links (see the module doc)."""

    def __init__(self, fleet: Fleet, encoder: TelemetryEncoder) -> None:
        self.fleet = fleet
        self.kinds = KINDS if encoder is TelemetryEncoder.BATCHED else {}
        self.batched = np.zeros(len(BUILDERS), np.int64)  # frames built by the batched encoder, per stream

    def queue(self, snap: Snapshot, bs: list[int], ls: list[int], ss: list[int]) -> None:
        kinds = self.kinds
        if kinds and snap.arrays is not None and len(bs) >= MIN_BATCH:
            counts = np.bincount(ss, minlength=len(BUILDERS))
            use = {s for s in kinds if counts[s] >= MIN_BATCH}
            if use:
                self._queue_batched(snap, bs, ls, ss, use)
                return
        links, vehicles, quiet = self.fleet.links, self.fleet.vehicles, self.fleet.rebooting
        for b, li, s in zip(bs, ls, ss, strict=True):
            if not (quiet and b in quiet):
                links[b][li].queue(BUILDERS[s](snap, b, vehicles[b]))

    def _queue_batched(self, snap: Snapshot, bs: list[int], ls: list[int], ss: list[int], use: set[int]) -> None:
        links, vehicles, quiet = self.fleet.links, self.fleet.vehicles, self.fleet.rebooting
        batches = {s: _Batch() for s in use}
        targets: list[Link | None] = []
        prev: Link | None = None
        k = 0  # rows already queued on this link in this frame (the rows come grouped by link)
        for i, (b, li, s) in enumerate(zip(bs, ls, ss, strict=True)):
            link = links[b][li]
            if (quiet and b in quiet) or link.muted:
                targets.append(None)
                continue
            k = k + 1 if link is prev else 0
            prev = link
            targets.append(link)
            batch = batches.get(s)
            if batch is not None:
                mav = link.mav
                sg = mav.signing
                signed = bool(sg.sign_outgoing)
                batch.index.append(i)
                batch.ids.append((b, (mav.seq + k) & 0xFF, mav.srcSystem, mav.srcComponent,
                                  sg.link_id if signed else 0, sg.timestamp + k if signed else 0))  # fmt: skip
                batch.boot.append(vehicles[b].boot_time)
                batch.keys.append(sg.secret_key if signed else None)
        frames: list[bytes | None] = [None] * len(bs)
        for s, batch in batches.items():
            if batch.index:
                self._encode(snap, s, batch, frames)
        for i, link in enumerate(targets):
            if link is not None:
                f = frames[i]
                if f is not None:
                    link.queue_frame(f)
                else:
                    b = bs[i]
                    link.queue(BUILDERS[ss[i]](snap, b, vehicles[b]))

    def _encode(self, snap: Snapshot, s: int, batch: _Batch, frames: list[bytes | None]) -> None:
        """Encode one stream's rows (one call per signing key, nearly always one) into ``frames``."""
        assert snap.arrays is not None
        cls, columns = KINDS[s]
        ids = np.array(batch.ids, np.int64).reshape(-1, 6)
        boot = np.array(batch.boot, np.float64)
        for key in dict.fromkeys(batch.keys):
            sel = np.arange(len(batch.keys)) if len(set(batch.keys)) == 1 else _where(batch.keys, key)
            r = rows(ids[sel, 0], snap.time_boot_ms, snap.time_usec, boot[sel], snap.gps)
            part = ids[sel]
            sign = None if key is None else Signing(key, part[:, 4], part[:, 5].astype(np.uint64))
            out = encode(cls, columns(snap.arrays, r), part[:, 1], part[:, 2], part[:, 3], sign).frames()
            for j, f in zip(sel.tolist(), out, strict=True):
                frames[batch.index[j]] = f
            self.batched[s] += len(out)


def _where(keys: Sequence[bytes | None], key: bytes | None) -> np.ndarray:
    return np.array([j for j, k in enumerate(keys) if k == key], np.intp)
