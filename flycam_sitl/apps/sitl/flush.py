"""When a vehicle's queued telemetry goes out: every ``API_EVERY`` frames on its API link, every ``GCS_EVERY`` on
its GCS link, staggered over the fleet (vehicle i's link at the frames f with f % every == i % every).

Fewer datagrams are fewer system calls (``sendto`` on loopback costs the sender the receiver's delivery too: it was a
fifth of a 300-vehicle fleet's frame) for a bounded extra latency: at most API_EVERY - 1 frames (10 ms at the default
10 ms frame) on the API link, which offboard controllers close their loop on, and GCS_EVERY - 1 frames (40 ms) on the
GCS link, whose ground station only displays. Messages per second per stream are unchanged (a datagram just carries
more frames). Command answers are not held: the fleet's poll flushes a link as soon as handling a datagram queued one
(with the staged telemetry before it); a datagram that queued nothing (a setpoint) leaves the link's staged
telemetry for its frame of the plan.

The plan also owns the fleet's :class:`~flycam_sitl.adapters.mavlink.link_out.OutStage`: every unsigned link is
attached to it (its seq, datagram being filled and out-counters in arrays), so that :meth:`FlushPlan.flush` sends
the due links' datagrams that are only staged telemetry in one compiled loop, and flushes the others (command
answers queued behind, several remotes, a fault model or a tlog) with ``Link.flush`` as before.
"""

from __future__ import annotations

import math

import numpy as np

from flycam_sitl.adapters.mavlink.link import Link
from flycam_sitl.adapters.mavlink.link_out import OutStage

API_EVERY = 2
GCS_EVERY = 5
FEW = 8  # due staged links below which each is flushed by Link.flush


class FlushPlan:
    """The links to flush in each frame (``due(frame)``), precomputed over one period of the per-link cycles."""

    def __init__(self, links: list[list[Link]], every: tuple[int, ...] = (API_EVERY, GCS_EVERY),
                 staged: bool = False) -> None:  # fmt: skip
        self.period = math.lcm(*every)
        self.groups = [
            [lk for i, vehicle in enumerate(links) for li, lk in enumerate(vehicle) if (k - i) % every[li] == 0]
            for k in range(self.period)
        ]
        flat = [lk for vehicle in links for lk in vehicle]
        self.stage = OutStage(len(flat) if staged else 0)
        self.row = {lk: lk.attach(self.stage) if staged else -1 for lk in flat}  # -1: signed, not staged
        self.rows = [np.array([self.row[lk] for lk in g if self.row[lk] >= 0], np.int64) for g in self.groups]
        self.unstaged = [[lk for lk in g if self.row[lk] < 0] for g in self.groups]
        self.by_row = {r: lk for lk, r in self.row.items() if r >= 0}

    def _flush_row(self, row: int) -> None:
        self.by_row[row].flush()

    def due(self, frame: int) -> list[Link]:
        return self.groups[frame % self.period]

    def flush(self, frame: int) -> None:
        """Send what the links due in ``frame`` hold (staged telemetry in one compiled loop, the rest per link)."""
        k = frame % self.period
        if len(self.rows[k]) >= FEW:
            self.stage.flush_rows(self.rows[k], self._flush_row)
        else:  # a small fleet: the compiled call's fixed cost is more than a few Link.flush
            for link in self.groups[k]:
                if link.has_pending():
                    link.flush()
            return
        for link in self.unstaged[k]:
            if link.has_pending():
                link.flush()
