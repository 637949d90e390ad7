"""The fleet's batched inbound path (``FleetConfig.inbound`` BATCHED, the default): the hot messages of one frame
decoded and applied at once, with the results of the per-message path.

Each unsigned link hands the datagrams made only of valid SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET and
HEARTBEAT frames (adapters/mavlink/batch_decode.py) to :class:`Inbound`, which holds them until :meth:`Inbound.flush`:
at the start of the next frame (``Fleet.step_frame``, before the physics), before any other datagram is handled (so
a COMMAND_LONG or PARAM_SET still sees every setpoint that came before it), and after a fault model's held datagrams
(``Link.pump``). Nothing reads the setpoint rows between two polls, so a setpoint written at the start of the frame
flies exactly as one written when it was read. Then:

1. the frames are put in rounds: round k holds the k-th frame of each vehicle, so that a vehicle's frames are still
   applied in their order (a setpoint without yaw keeps the heading reference the one before it set; the last valid
   setpoint of a vehicle in a frame is the one it flies, as before);
2. per round, the setpoints are unpacked in one ``numpy.frombuffer``; if there are at least ``MIN_BATCH`` of them
   they are validated as columns (adapters/mavlink/offboard_batch.py) and a row takes the fast path if it is a valid
   LOCAL_NED setpoint addressed to the vehicle (target_system 0 or its sysid, target_component 0 or 1: the router's
   rule), the vehicle is not rebooting and its personality writes setpoints as they come
   (``Personality.setpoints_as_given``: PX4; ArduCopter has its own guided rules). The offboard capability remembers
   it (loss timer, last target) and, if the personality accepts setpoints now (PX4: OFFBOARD and armed), it is
   written with the others of its round in one call (apps/sitl/offboard_rows.py);
3. every other row (a smaller round, another frame, a refused setpoint with its reason, wrong target ids,
   ArduCopter, attitude targets, heartbeats) becomes the pymavlink message object that pymavlink would have decoded
   (batch_decode.message) and goes through the vehicle's router as before.

A vehicle whose personality raises is isolated as before (isolation.py); if the batched writer itself raised, its
rows are written again one by one, each under the isolation guard. One difference: the offboard capability's wall
time of a setpoint (``last_wall``, half of the loss timer) is the flush's, at most a frame after it was read.
"""

from __future__ import annotations

import logging
import time
from functools import partial
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from flycam_sitl.adapters.mavlink.batch_decode import SET_POSITION_TARGET, Frame, message, payload_of, unpack
from flycam_sitl.adapters.mavlink.link import Handler, Link
from flycam_sitl.adapters.mavlink.offboard_batch import PositionTargets, position_targets
from flycam_sitl.apps.sitl.config import InboundPath
from flycam_sitl.apps.sitl.offboard_rows import write_offboard_rows

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.fleet import Fleet

log = logging.getLogger("flycam_sitl.sitl")
_WHERE = "its SET_POSITION_TARGET_LOCAL_NED handler"  # as isolation.handle names it
MIN_BATCH = 8  # setpoints of a round below which each goes through the router (benchmarks/inbound_cost.py)


class _Entry(NamedTuple):
    vehicle: int
    link: Link
    handle: Handler
    data: bytes
    frame: Frame


class Inbound:
    """The batched inbound path of one fleet (a link's ``fast`` sink)."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self._vehicle: dict[Link, int] = {}
        self._pending: list[_Entry] = []
        self.batched_rows = 0  # setpoints written by the batched writer (the others went through the router)
        # per vehicle (both fixed when it is made): its sysid, and whether its personality writes setpoints as given
        self._sysid = np.array([v.sysid for v in fleet.vehicles], np.int64)
        self._as_given = np.array([v.personality.setpoints_as_given() for v in fleet.vehicles], bool)
        if fleet.config.inbound is not InboundPath.BATCHED:
            return
        for i, links in enumerate(fleet.links):
            for link in links:
                if link.signing is None:  # signed links: pymavlink checks every signature
                    link.fast = self
                    self._vehicle[link] = i

    def take(self, link: Link, data: bytes, frames: list[Frame], handle: Handler) -> None:
        i = self._vehicle[link]
        if len(frames) == 1:  # nearly always: one setpoint per datagram
            self._pending.append(_Entry(i, link, handle, data, frames[0]))
        else:
            self._pending.extend(_Entry(i, link, handle, data, f) for f in frames)

    def flush(self) -> None:
        """Apply everything held, vehicle by vehicle in arrival order; send the answers it caused."""
        pending = self._pending
        if not pending:
            return
        self._pending = []
        depth: dict[int, int] = {}
        rounds: list[list[_Entry]] = []
        for e in pending:
            k = depth.get(e.vehicle, 0)
            depth[e.vehicle] = k + 1
            if k == len(rounds):
                rounds.append([])
            rounds[k].append(e)
        for entries in rounds:
            self._round(entries)
        for link in {e.link for e in pending}:
            if link.has_unstaged():  # an answer (staged telemetry waits for the plan)
                link.flush()

    def _round(self, entries: list[_Entry]) -> None:
        """Frames of distinct vehicles: setpoints batched, the rest one by one as pymavlink messages."""
        setpoints = [e for e in entries if e.frame.msg_id == SET_POSITION_TARGET]
        if setpoints:
            self._setpoints(setpoints)
        for kind in {e.frame.msg_id for e in entries} - {SET_POSITION_TARGET}:
            same = [e for e in entries if e.frame.msg_id == kind]
            self._one_by_one(same, unpack(kind, [payload_of(e.data, e.frame) for e in same]).tolist())

    @staticmethod
    def _one_by_one(entries: list[_Entry], rows: list[tuple[object, ...]]) -> None:
        for e, row in zip(entries, rows, strict=True):
            e.handle(message(e.data, e.frame, row))

    def _setpoints(self, entries: list[_Entry]) -> None:
        rows = unpack(SET_POSITION_TARGET, [payload_of(e.data, e.frame) for e in entries])
        if len(entries) < MIN_BATCH:  # the columns would cost more than they save
            self._one_by_one(entries, rows.tolist())
            return
        ok, targets = position_targets(rows)
        rank = (np.cumsum(ok) - 1).tolist()
        b = np.fromiter((e.vehicle for e in entries), np.int64, len(entries))
        ts, tc = rows["target_system"], rows["target_component"]
        fast = ok & ((ts == 0) | (ts == self._sysid[b])) & ((tc == 0) | (tc == 1)) & self._as_given[b]
        quiet = self.fleet.rebooting  # Vehicle.offline
        if quiet:
            fast &= ~np.isin(b, list(quiet))
        vehicles, isolation = self.fleet.vehicles, self.fleet.isolation
        wall = time.monotonic()
        idx: list[int] = []
        picked: list[int] = []
        propagate: list[bool] = []
        for j in np.flatnonzero(fast).tolist():
            v = vehicles[entries[j].vehicle]
            r = rank[j]
            try:
                if v.offboard.take_batched(targets, r, wall):
                    idx.append(v.index)
                    picked.append(r)
                    propagate.append(bool(v.params["FC_SP_PROPAGATE"]))
            except Exception as exc:  # noqa: BLE001 - as isolation.handle: this vehicle is isolated, the rest goes on
                isolation.failed(v, exc, _WHERE)
        if idx:
            self._write(targets, idx, picked, propagate)
        slow = np.flatnonzero(~fast)
        if len(slow):
            self._one_by_one([entries[j] for j in slow.tolist()], rows[slow].tolist())

    def _write(self, targets: PositionTargets, idx: list[int], rows: list[int], propagate: list[bool]) -> None:
        arrays = self.fleet.arrays
        try:
            write_offboard_rows(arrays, idx, targets, rows, propagate)
            self.batched_rows += len(idx)
        except Exception:  # noqa: BLE001 - a bug of the batched writer: the rows go through the one-row writer
            log.exception("batched setpoint writer failed; writing the %d rows one by one", len(idx))
            for b, r, p in zip(idx, rows, propagate, strict=True):
                target = targets.target(r)
                self.fleet.isolation.guard(self.fleet.vehicles[b], partial(arrays.offboard, b, target, p), _WHERE)
