"""The fleet's due telemetry onto its links: the periodic streams batch-encoded, the rest through pymavlink.

``Fleet.step_frame`` hands the (vehicle, link, stream) rows the StreamTable says are due (grouped by vehicle and
link, streams in column order) to :meth:`StreamQueue.queue`. With the batched encoder (``FleetConfig.
telemetry_encoder``, default) every stream of adapters/mavlink/telemetry_arrays.BATCHED that is due on at least
``MIN_BATCH`` rows is built for all of them in one ``batch_encode.encode_array`` call, straight from the snapshot's
arrays; the other rows (HEARTBEAT, SYS_STATUS, MISSION_CURRENT, ... read per-vehicle Python state) are packed by
pymavlink. Each row's sequence number and signing timestamp is its link's current one plus its rank among the
link's rows of this frame. One numba gather then lays every frame out in the rows' order in one buffer, and each
link queues its contiguous run of it with one ``Link.queue_frames`` call. Sequence numbers, signatures, frame order,
datagram boundaries and the link fault models see exactly what the pymavlink path (``Link.queue`` per row) produces.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.mavlink.batch_encode import BatchEncodeError, Signing, encode_array
from flycam_sitl.adapters.mavlink.link import Link
from flycam_sitl.adapters.mavlink.link_out import OutStage
from flycam_sitl.adapters.mavlink.stream_phases import ALIGN_ROWS
from flycam_sitl.adapters.mavlink.telemetry import (
    BUILDERS,
    NAMES,
    PRESENT,
    Snapshot,
    sys_status_health,
    sys_status_row,
)
from flycam_sitl.adapters.mavlink.telemetry_arrays import BATCHED, VEHICLE_FIELDS, rows
from flycam_sitl.adapters.mavlink.telemetry_home import clip_int
from flycam_sitl.apps.sitl.config import TelemetryEncoder
from flycam_sitl.core.so3 import R_to_quat

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.fleet import Fleet

# rows of one stream below which pymavlink is as cheap as a batched call (~25-40 us a call; measured: docs/mavlink.md);
# the StreamTable aligns the phases of batch-encodable streams of big fleets to reach it
MIN_BATCH = ALIGN_ROWS
KINDS = {NAMES.index(name): spec for name, spec in BATCHED.items()}
I64 = NDArray[np.int64]


@numba.njit(cache=True, nogil=True)
def _gather(src: NDArray[np.uint8], start: I64, length: I64) -> tuple[NDArray[np.uint8], I64]:
    """Frames ``src[start[i]:start[i] + length[i]]`` back to back in row order, and their offsets."""
    n = len(start)
    offsets = np.empty(n + 1, np.int64)
    offsets[0] = 0
    for i in range(n):
        offsets[i + 1] = offsets[i] + length[i]
    out = np.empty(offsets[n], np.uint8)
    for i in range(n):
        o, s = offsets[i], start[i]
        for k in range(length[i]):
            out[o + k] = src[s + k]
    return out, offsets


class _Frame:
    """The kept rows of one frame: per row its link group, rank in the group, seq and signing timestamp; per group
    its link, signing key and counters before the frame."""

    def __init__(self, key: I64, flat: list[Link], signed: bool, stage: OutStage | None, rowkey: I64) -> None:
        n = len(key)
        new = np.ones(n, bool)
        new[1:] = key[1:] != key[:-1]
        self.starts = np.flatnonzero(new)  # first row of each link's run (rows come grouped by link)
        self.group = np.cumsum(new) - 1
        self.rank = np.arange(n) - self.starts[self.group]
        self.links = links = [flat[j] for j in key[self.starts].tolist()]
        self.rows = rowkey[key[self.starts]]  # each group's row in the fleet's OutStage (-1: signed, not staged)
        if stage is None:
            self.seq0 = np.fromiter((lk.mav.seq for lk in links), np.int64, len(links))
        else:  # every link keeps its seq in the stage
            self.seq0 = stage.seq[self.rows]
        self.seq = (self.seq0[self.group] + self.rank) & 0xFF
        self.stamp0 = np.zeros(len(links), np.uint64)
        self.keys: list[bytes | None] = [None] * len(links)
        if signed:
            signs = [lk.mav.signing for lk in links]
            self.keys = [sg.secret_key if sg.sign_outgoing else None for sg in signs]
            self.stamp0 = np.array([sg.timestamp for sg in signs], np.uint64)
        self.stamp = self.stamp0[self.group] + self.rank.astype(np.uint64)


class StreamQueue:
    """Queues a frame's due telemetry on the fleet's links (see the module doc)."""

    def __init__(self, fleet: Fleet, encoder: TelemetryEncoder) -> None:
        self.fleet = fleet
        self.kinds = KINDS if encoder is TelemetryEncoder.BATCHED else {}
        self.batched = np.zeros(len(BUILDERS), np.int64)  # frames built by the batched encoder, per stream
        self._flat: list[Link] = []  # link of row key b * width + li
        self._width = 1
        self._signed = False
        self._ids = np.zeros((0, 2), np.int64)  # sysid, compid per key (fixed when the link is made)
        self._sysid = self._compid = np.zeros(0, np.int64)
        self._stage: OutStage = fleet._flush.stage  # the links' staged outgoing arrays (flush.py, link_out.py)
        self._rowkey = np.zeros(0, np.int64)  # stage row per key
        self._vehicles = 0  # vehicles whose links _flat holds
        self._all_staged = False
        self.boot = np.array([v.boot_time for v in fleet.vehicles], np.float64)  # kept by the reboot hook
        self.rate = np.array([v.clock_rate for v in fleet.vehicles], np.float64)  # boot-clock drift (fixed)
        for v in fleet.vehicles:
            v.on_reboot.append(self._rebooted)
        # load the compiled kernels now (numba cache), not in the first frame of the real-time loop
        R_to_quat(np.eye(3)[None])  # the snapshot's (either encoder)
        clip_int(np.zeros(1), 0, 1)
        if self.kinds:
            _gather(np.zeros(1, np.uint8), np.zeros(1, np.int64), np.ones(1, np.int64))

    def _rebooted(self, b: int) -> None:
        self.boot[b] = self.fleet.vehicles[b].boot_time

    def queue(self, snap: Snapshot, b: I64, li: I64, s: I64) -> None:
        """Queue the rows (vehicle ``b``, link ``li``, stream ``s``; arrays grouped by vehicle and link)."""
        kinds = self.kinds
        if kinds and len(b) >= MIN_BATCH:
            counts = np.bincount(s, minlength=len(BUILDERS))
            if any(counts[k] >= MIN_BATCH for k in kinds):
                self._queue_batched(snap, b, li, s)
                return
        links, vehicles, quiet = self.fleet.links, self.fleet.vehicles, self.fleet.rebooting
        for v, lk, st in zip(b.tolist(), li.tolist(), s.tolist(), strict=True):
            if not (quiet and v in quiet):
                links[v][lk].queue(BUILDERS[st](snap, v, vehicles[v]))

    def _links(self) -> list[Link]:
        links = self.fleet.links
        if links and self._vehicles != len(links):  # a vehicle's links are fixed when it is made
            self._width = w = max(len(v) for v in links)
            self._flat = [v[li] if li < len(v) else v[0] for v in links for li in range(w)]
            self._ids = np.array([(lk.mav.srcSystem, lk.mav.srcComponent) for lk in self._flat], np.int64)
            self._sysid = np.ascontiguousarray(self._ids[:, 0])  # contiguous columns: encode_array takes them as is
            self._compid = np.ascontiguousarray(self._ids[:, 1])
            self._signed = any(lk.mav.signing.sign_outgoing for lk in self._flat)
            rows = self.fleet._flush.row
            self._rowkey = np.array([rows.get(lk, -1) for lk in self._flat], np.int64)
            self._vehicles = len(links)
            self._all_staged = bool(np.all(self._rowkey >= 0))  # unsigned links: always (Fleet's FlushPlan)
        return self._flat

    def _queue_batched(self, snap: Snapshot, b: I64, li: I64, s: I64) -> None:
        flat = self._links()
        key = b * self._width + li
        # rows a muted link or a rebooting vehicle drops (Link.queue drops them without advancing seq)
        stage = self._stage if self._all_staged else None
        if stage is None:
            keep = ~np.fromiter((lk.muted for lk in flat), bool, len(flat))[key]
        else:  # Link.muted mirrored in the stage
            keep = ~stage.muted[self._rowkey[key]]
        quiet = self.fleet.rebooting
        if quiet:
            keep &= ~np.isin(b, list(quiet))
        kept = np.flatnonzero(keep)
        if not len(kept):
            return
        k, s, b = key[kept], s[kept], b[kept]
        fr = _Frame(k, flat, self._signed, stage, self._rowkey)
        n = len(k)
        start = np.zeros(n, np.int64)
        length = np.zeros(n, np.int64)
        done = np.zeros(n, bool)
        parts: list[NDArray[np.uint8]] = []
        size = 0
        for kind in self.kinds:
            sel = np.flatnonzero(s == kind)
            if len(sel) >= MIN_BATCH:
                for sub, out, offsets in self._encode(snap, kind, sel, b, k, fr):
                    start[sub] = size + offsets[:-1]
                    length[sub] = np.diff(offsets)
                    done[sub] = True
                    parts.append(out)
                    size += len(out)
        rest = np.flatnonzero(~done)
        if len(rest):
            packed = self._pack(snap, rest, b, s, fr)
            lens = np.fromiter((len(p) for p in packed), np.int64, len(packed))
            start[rest] = size + np.cumsum(lens) - lens
            length[rest] = lens
            parts.append(np.frombuffer(b"".join(packed), np.uint8))
        out, offsets = _gather(np.concatenate(parts), start, length)
        first, last = fr.starts, np.append(fr.starts[1:], n)
        staged = self._stage.fits(fr.rows, offsets[last] - offsets[first])
        self._stage.queue_runs(fr.rows[staged], out, offsets, first[staged], last[staged])  # one compiled call
        rest = np.flatnonzero(~staged)
        if len(rest):  # a signed link, bytes of the link's own queued before, a run past the datagram limit
            data, off = out.tobytes(), offsets.tolist()
            for g, a, e in zip(rest.tolist(), first[rest].tolist(), last[rest].tolist(), strict=True):
                fr.links[g].queue_frames(data, off, a, e)

    def _pack(self, snap: Snapshot, rest: I64, b: I64, s: I64, fr: _Frame) -> list[bytes]:
        """pymavlink frames of the rows ``rest``, each with its row's seq and signing timestamp (the links' own
        counters are put back after: ``Link.queue_frames`` advances them)."""
        vehicles = self.fleet.vehicles
        touched = set()
        packed = []
        for v, st, g, sq, ts in zip(b[rest].tolist(), s[rest].tolist(), fr.group[rest].tolist(),
                                    fr.seq[rest].tolist(), fr.stamp[rest].tolist(), strict=True):  # fmt: skip
            mav = fr.links[g].mav
            touched.add(g)
            mav.seq = sq
            if fr.keys[g] is not None:
                mav.signing.timestamp = ts
            packed.append(BUILDERS[st](snap, v, vehicles[v]).pack(mav))
        for g in touched:
            mav = fr.links[g].mav
            mav.seq = int(fr.seq0[g])
            if fr.keys[g] is not None:
                mav.signing.timestamp = int(fr.stamp0[g])
        return packed

    def _vehicle_fields(self, snap: Snapshot, kind: int, b: I64) -> dict[str, object]:
        """The optional ``Rows`` field stream ``kind`` reads (telemetry_arrays.VEHICLE_FIELDS), for rows ``b``."""
        need = VEHICLE_FIELDS.get(NAMES[kind])
        if need == "unix_usec":
            return {"unix_usec": snap.time_unix_usec}
        if need == "home":
            return {
                "home": (
                    np.asarray(snap.home_lat_e7)[b],
                    np.asarray(snap.home_lon_e7)[b],
                    np.asarray(snap.home_alt_mm)[b],
                )
            }
        vehicles = self.fleet.vehicles
        if need == "landed":
            return {"landed": np.fromiter((vehicles[v].landed_state for v in b.tolist()), np.int64, len(b))}
        if need == "status":
            return {"status": self._status(b), "load": snap.load, "present": PRESENT}
        return {}

    def _status(self, b: I64) -> I64:
        """(k, 4) SYS_STATUS fields of the rows ``b`` (telemetry.sys_status_row's): the battery's as columns of the
        fleet's packs, the health bits per vehicle."""
        vehicles, pack = self.fleet.vehicles, self.fleet.battery
        bl = b.tolist()
        cols = pack.sys_status_columns(b) if all(vehicles[v].battery is pack for v in bl) else None
        if cols is None:
            return np.array([sys_status_row(vehicles[v]) for v in bl], np.int64).reshape(-1, 4)
        healthy, fields = cols
        out = np.empty((len(bl), 4), np.int64)
        out[:, 0] = [sys_status_health(vehicles[v], ok) for v, ok in zip(bl, healthy.tolist(), strict=True)]
        out[:, 1:] = fields
        return out

    def _encode(self, snap: Snapshot, kind: int, sel: I64, b: I64, k: I64, fr: _Frame
                ) -> list[tuple[I64, NDArray[np.uint8], I64]]:  # fmt: skip
        """One stream's rows ``sel`` encoded (one call per signing key, nearly always one): (rows, frames,
        offsets) per call; rows whose values pymavlink refuses too are left out (they go to the builders)."""
        cls, columns = KINDS[kind]
        g = fr.group[sel]
        keys = [fr.keys[j] for j in g.tolist()] if self._signed else [None]
        out = []
        for secret in dict.fromkeys(keys):
            sub = sel if len(keys) == keys.count(secret) or not self._signed else sel[[x == secret for x in keys]]
            r = rows(b[sub], snap.time_boot_ms, snap.time_usec, self.boot[b[sub]], snap.gps, self.rate[b[sub]],
                     **self._vehicle_fields(snap, kind, b[sub]))  # fmt: skip
            sign = None
            if secret is not None:
                link_id = np.array([fr.links[j].mav.signing.link_id for j in fr.group[sub].tolist()], np.int64)
                sign = Signing(secret, link_id, fr.stamp[sub])
            ks = k[sub]
            try:
                frames, offsets = encode_array(cls, columns(snap.arrays, r), fr.seq[sub], self._sysid[ks],
                                               self._compid[ks], sign)  # fmt: skip
            except BatchEncodeError:  # a value pymavlink refuses too: its rows go to the builders, as without batching
                continue
            out.append((sub, frames, offsets))
            self.batched[kind] += len(sub)
        return out
