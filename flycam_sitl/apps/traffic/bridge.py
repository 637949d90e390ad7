"""The traffic bridge: every vehicle whose agent is gone stays on the bus, as its ground station sees it.

A formation agent publishes its own vehicle's state; when the agent dies (or stops) its vehicle flies on under its
autopilot (PX4's offboard-loss failsafe: Hold or RTL, climbing; ArduCopter: it brakes) and nobody else would publish it.
The bridge holds the fleet's GCS links (:class:`GcsLinks`: the vehicle's own estimate, never ground truth) and the
agents' liveliness tokens (:class:`AgentTokens`), and publishes a TrafficState of every vehicle that flies (armed, or
above home) while its agent holds no token (at once when the agent left; after NEVER_SEEN_GRACE_S for an agent never
seen) under ``flycam/<fleet>/cell/<ix>/<iy>/<iz>/traffic/<id>`` (its cell, as an agent's state is keyed), stamped on the
team clock (UTC from the vehicle's SYSTEM_TIME, as the agents stamp their own states; asked at 1 Hz of a flying vehicle
that sends none, and nothing published before it came), at ``rate_hz``: it asks that vehicle for GLOBAL_POSITION_INT at
that rate (and for its default rate again when the agent is back). Agents keep traffic in their repulsion, without a
formation slot (docs/agent.md).

Vehicle ``id`` (the camera index) is ``block * 250 + sysid - sysid_base`` (adapters/mavlink/addressing.py: block b is
the b-th GCS port); a vehicle outside ``0 .. cameras - 1`` is ignored.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.addressing import BLOCK_SIZE
from flycam_sitl.adapters.mavlink.client.gcs_links import GcsLinks, GcsVehicle
from flycam_sitl.adapters.zenoh_bus import codec, keys
from flycam_sitl.adapters.zenoh_bus.cells import CellPublisher
from flycam_sitl.adapters.zenoh_bus.tokens import AgentTokens

log = logging.getLogger("flycam_sitl.traffic")

TRAFFIC_HZ = 10.0  # GLOBAL_POSITION_INT asked of a vehicle without its agent (s of its clock^-1)
TOKEN_GRACE_S = 0.5  # wall s after subscribing before an absent token counts (the declared ones arrive first)
#: wall s a vehicle whose agent was never on the bus must fly before it counts as traffic: an agent arms its vehicle
#: a moment before its first state (and token) goes out; an agent that was on the bus and left counts at once
NEVER_SEEN_GRACE_S = 2.0
ASK_EVERY_S = 2.0  # wall s between two rate requests to one vehicle (they are fire and forget)
CLOCK_HZ = 1.0  # SYSTEM_TIME asked of a flying vehicle whose UTC is not known yet (ArduPilot sends none unasked)
AIRBORNE_M = 0.5  # m above home: the airborne flag (the agent's threshold, apps/agent/phases.py)
POLL_S = 0.05


@dataclass
class TrafficStats:
    """What the bridge published: samples per camera id, and when each camera first became traffic (wall)."""

    published: dict[int, int] = field(default_factory=dict)
    episodes: dict[int, int] = field(default_factory=dict)  # times each camera became traffic
    bad_datagrams: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {"published": {str(k): v for k, v in sorted(self.published.items())},
                "episodes": {str(k): v for k, v in sorted(self.episodes.items())},
                "bad_datagrams": self.bad_datagrams}  # fmt: skip


@dataclass
class _Watch:
    fast: bool = False  # GLOBAL_POSITION_INT asked at the traffic rate
    asked_wall: float = -1e9
    clock_asked_wall: float = -1e9  # SYSTEM_TIME last asked (until the vehicle's UTC is known)
    traffic: bool = False  # published as traffic now
    flying_since: float | None = None  # wall time it was first seen flying (armed or above home), None: not flying
    seq: int = 0


class TrafficBridge:
    """Publish on ``z`` the traffic of fleet ``fleet`` (``cameras`` agents) from ``links``; cells of ``rho``."""

    def __init__(self, z: Any, fleet: str, cameras: int, links: GcsLinks, rho: float, sysid_base: int = 1,
                 rate_hz: float = TRAFFIC_HZ) -> None:  # fmt: skip
        self.z = z
        self.fleet = keys.check_fleet(fleet)
        self.cameras = int(cameras)
        self.links = links
        self.rho = float(rho)
        self.sysid_base = int(sysid_base)
        self.rate_hz = float(rate_hz)
        self.tokens = AgentTokens()
        self.stats = TrafficStats()
        self._watch: dict[int, _Watch] = {}
        self._pubs: dict[int, CellPublisher] = {}

    def camera_of(self, veh: GcsVehicle) -> int | None:
        i = veh.block * BLOCK_SIZE + veh.sysid - self.sysid_base
        return i if 0 <= veh.sysid - self.sysid_base < BLOCK_SIZE and 0 <= i < self.cameras else None

    def run(self, stop: threading.Event) -> None:
        """Bridge until ``stop`` is set."""
        with self.tokens.attached(self.z, self.fleet):
            try:
                while not stop.is_set():
                    self.step(POLL_S)
            finally:
                for pub in self._pubs.values():
                    pub.close()
                self._pubs.clear()

    def step(self, timeout: float) -> None:
        fresh = {id(v) for v in self.links.poll(timeout)}
        now = time.monotonic()
        self.stats.bad_datagrams = self.links.bad
        judging = self.tokens.attached_wall is not None and now - self.tokens.attached_wall >= TOKEN_GRACE_S
        for veh in list(self.links.vehicles.values()):
            i = self.camera_of(veh)
            if i is None:
                continue
            w = self._watch.setdefault(i, _Watch())
            flying = veh.armed or veh.relative_alt > AIRBORNE_M  # a disarmed vehicle on the ground is no traffic
            if not flying:
                w.flying_since = None
            elif w.flying_since is None:
                w.flying_since = now
            lost = self.tokens.seen(i) or (w.flying_since is not None and now - w.flying_since >= NEVER_SEEN_GRACE_S)
            orphan = judging and flying and lost and not self.tokens.alive(i)
            self._rates(veh, w, orphan, now)
            if flying and not veh.clock.team.valid and now - w.clock_asked_wall >= ASK_EVERY_S:
                self.links.set_rate(veh, CLOCK_HZ, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME)
                w.clock_asked_wall = now
            if orphan != w.traffic:
                w.traffic = orphan
                if orphan:
                    self.stats.episodes[i] = self.stats.episodes.get(i, 0) + 1
                log.info(
                    "vehicle %d (sysid %d): %s",
                    i,
                    veh.sysid,
                    "agent gone: publishing it as traffic" if orphan else "agent back: traffic ends",
                )
            if orphan and id(veh) in fresh and veh.clock.team.valid:
                self._publish(i, veh, w)  # stamped on the team clock, as the agents stamp (never a boot clock)

    def _rates(self, veh: GcsVehicle, w: _Watch, orphan: bool, now: float) -> None:
        if orphan:
            slow = now - veh.position_wall > 2.0 / self.rate_hz
            if (not w.fast or slow) and now - w.asked_wall >= ASK_EVERY_S:
                self.links.set_rate(veh, self.rate_hz)
                w.fast, w.asked_wall = True, now
        elif w.fast:
            self.links.set_rate(veh, 0.0)  # its default rate again
            w.fast = False

    def _publish(self, i: int, veh: GcsVehicle, w: _Watch) -> None:
        flags = codec.TRAFFIC_ARMED if veh.armed else 0
        if veh.relative_alt > AIRBORNE_M:
            flags |= codec.TRAFFIC_AIRBORNE
        w.seq += 1
        state = codec.TrafficState(agent_id=i, t=veh.t, x=veh.x, v=veh.v, q=veh.q, flags=flags, sysid=veh.sysid,
                                   autopilot=veh.autopilot, seq=w.seq)  # fmt: skip
        try:
            payload = codec.encode_traffic(state)
        except (codec.PayloadError, ValueError) as exc:
            log.warning("vehicle %d: not publishing a bad state: %s", i, exc)
            return
        pub = self._pubs.get(i)
        if pub is None:
            pub = self._pubs[i] = CellPublisher(self.z, self.fleet, i, self.rho, traffic=True)
        pub.put(payload, state.x)
        self.stats.published[i] = self.stats.published.get(i, 0) + 1


class BridgeThread:
    """A :class:`TrafficBridge` on a thread of its own (``fly``: beside the ground-truth recorder), for a block."""

    def __init__(self, bridge: TrafficBridge) -> None:
        self.bridge = bridge
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="traffic-bridge", daemon=True)
        self.error: BaseException | None = None

    def _run(self) -> None:
        try:
            self.bridge.run(self._stop)
        except Exception as exc:  # noqa: BLE001 - reported by the owner (fly records it)
            self.error = exc
            log.exception("traffic bridge failed")

    def __enter__(self) -> BridgeThread:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(5.0)
