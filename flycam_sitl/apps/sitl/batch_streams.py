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
from typing import TYPE_CHECKING

import numpy as np

from flycam_sitl.adapters.mavlink.batch_encode import BatchEncodeError, Signing, encode
from flycam_sitl.adapters.mavlink.link import Link
from flycam_sitl.adapters.mavlink.telemetry import BUILDERS, NAMES, Snapshot
from flycam_sitl.adapters.mavlink.telemetry_arrays import BATCHED, rows
from flycam_sitl.apps.sitl.config import TelemetryEncoder

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.fleet import Fleet

# rows of one stream below which pymavlink is as cheap as a batched call (~25-40 us a call; measured: docs/mavlink.md)
MIN_BATCH = 24
KINDS = {NAMES.index(name): spec for name, spec in BATCHED.items()}


class StreamQueue:
    """Queues a frame's due telemetry on the fleet's links (see the module doc)."""

    def __init__(self, fleet: Fleet, encoder: TelemetryEncoder) -> None:
        self.fleet = fleet
        self.kinds = KINDS if encoder is TelemetryEncoder.BATCHED else {}
        self.batched = np.zeros(len(BUILDERS), np.int64)  # frames built by the batched encoder, per stream
        self._flat: list[Link] = []  # link of row key b * width + li
        self._width = 1
        self._ids = np.zeros((0, 2), np.int64)  # sysid, compid per key (fixed when the link is made)

    def queue(self, snap: Snapshot, bs: list[int], ls: list[int], ss: list[int]) -> None:
        kinds = self.kinds
        if kinds and len(bs) >= MIN_BATCH:
            counts = np.bincount(ss, minlength=len(BUILDERS))
            if any(counts[s] >= MIN_BATCH for s in kinds):
                self._queue_batched(snap, bs, ls, ss)
                return
        links, vehicles, quiet = self.fleet.links, self.fleet.vehicles, self.fleet.rebooting
        for b, li, s in zip(bs, ls, ss, strict=True):
            if not (quiet and b in quiet):
                links[b][li].queue(BUILDERS[s](snap, b, vehicles[b]))

    def _links(self) -> list[Link]:
        links = self.fleet.links
        if links and len(self._flat) != sum(len(v) for v in links):
            self._width = w = max(len(v) for v in links)
            self._flat = [v[li] if li < len(v) else v[0] for v in links for li in range(w)]
            self._ids = np.array([(lk.mav.srcSystem, lk.mav.srcComponent) for lk in self._flat], np.int64)
        return self._flat

    def _queue_batched(self, snap: Snapshot, bs: list[int], ls: list[int], ss: list[int]) -> None:
        flat = self._links()
        b, s = np.asarray(bs), np.asarray(ss)
        key = b * self._width + np.asarray(ls)
        # rows a muted link or a rebooting vehicle drops (Link.queue drops them without advancing seq)
        keep = ~np.fromiter((lk.muted for lk in flat), bool, len(flat))[key]
        quiet = self.fleet.rebooting
        if quiet:
            keep &= ~np.isin(b, list(quiet))
        kept = np.flatnonzero(keep)
        k = key[kept]
        # rank of a row among its link's rows of this frame (rows come grouped by link): its seq is the link's + rank
        pos = np.arange(len(k))
        rank = pos - np.maximum.accumulate(np.where(np.r_[True, k[1:] != k[:-1]], pos, 0))
        frames: list[bytes | None] = [None] * len(bs)
        uniq = np.unique(k)
        state = np.zeros((len(flat), 2), np.int64)  # seq, signing timestamp
        state[uniq] = [(flat[j].mav.seq, flat[j].mav.signing.timestamp) for j in uniq.tolist()]
        for kind in self.kinds:
            sel = np.flatnonzero(s[kept] == kind)
            if len(sel) >= MIN_BATCH:
                self._encode(snap, kind, kept[sel], k[sel], rank[sel], state, frames)
        links_of = [flat[j] for j in k.tolist()]
        vehicles = self.fleet.vehicles
        for i, link in zip(kept.tolist(), links_of, strict=True):
            f = frames[i]
            if f is not None:
                link.queue_frame(f)
            else:
                v = bs[i]
                link.queue(BUILDERS[ss[i]](snap, v, vehicles[v]))

    def _encode(self, snap: Snapshot, kind: int, rows_: np.ndarray, key: np.ndarray, rank: np.ndarray,
                state: np.ndarray, frames: list[bytes | None]) -> None:  # fmt: skip
        """Encode one stream's rows (one call per signing key, nearly always one) into ``frames``."""
        cls, columns = KINDS[kind]
        flat = self._flat
        vehicles = self.fleet.vehicles
        signs = [flat[j].mav.signing for j in key.tolist()]
        keys = [sg.secret_key if sg.sign_outgoing else None for sg in signs]
        b = key // self._width
        boot = np.array([vehicles[v].boot_time for v in b.tolist()], np.float64)
        seq = (state[key, 0] + rank) & 0xFF
        for secret in dict.fromkeys(keys):
            sel = np.arange(len(keys)) if len(keys) == keys.count(secret) else _where(keys, secret)
            r = rows(b[sel], snap.time_boot_ms, snap.time_usec, boot[sel], snap.gps)
            sign = None
            if secret is not None:
                link_id = np.array([signs[j].link_id for j in sel.tolist()], np.int64)
                sign = Signing(secret, link_id, (state[key[sel], 1] + rank[sel]).astype(np.uint64))
            ids = self._ids[key[sel]]
            try:
                out = encode(cls, columns(snap.arrays, r), seq[sel], ids[:, 0], ids[:, 1], sign).frames()
            except BatchEncodeError:  # a value pymavlink refuses too: its rows go to the builders, as without batching
                continue
            for i, f in zip(rows_[sel].tolist(), out, strict=True):
                frames[i] = f
            self.batched[kind] += len(out)


def _where(keys: Sequence[bytes | None], key: bytes | None) -> np.ndarray:
    return np.array([j for j, k in enumerate(keys) if k == key], np.intp)
