"""When a vehicle's queued telemetry goes out: every ``API_EVERY`` frames on its API link, every ``GCS_EVERY`` on
its GCS link, staggered over the fleet (vehicle i's link at the frames f with f % every == i % every).

Fewer datagrams are fewer system calls (``sendto`` on loopback costs the sender the receiver's delivery too: it was a
fifth of a 300-vehicle fleet's frame) for a bounded extra latency: at most API_EVERY - 1 frames (10 ms at the default
10 ms frame) on the API link, which offboard controllers close their loop on, and GCS_EVERY - 1 frames (40 ms) on the
GCS link, whose ground station only displays. Messages per second per stream are unchanged (a datagram just carries
more frames). Command answers are not held: the fleet's poll flushes a link as soon as it has handled a datagram.
"""

from __future__ import annotations

import math

from flycam_sitl.adapters.mavlink.link import Link

API_EVERY = 2
GCS_EVERY = 5


class FlushPlan:
    """The links to flush in each frame (``due(frame)``), precomputed over one period of the per-link cycles."""

    def __init__(self, links: list[list[Link]], every: tuple[int, ...] = (API_EVERY, GCS_EVERY)) -> None:
        self.period = math.lcm(*every)
        self.groups = [
            [lk for i, vehicle in enumerate(links) for li, lk in enumerate(vehicle) if (k - i) % every[li] == 0]
            for k in range(self.period)
        ]

    def due(self, frame: int) -> list[Link]:
        return self.groups[frame % self.period]
