"""One simulated vehicle: its state (armed, mode, landed state, timers) and clock, nothing autopilot-specific.

The vehicle does no physics: MAVLink traffic reaches it through a routing table that its capabilities
(apps/sitl/capabilities) filled in, and the autopilot's behaviour -- mode numbers and rules, takeoff, land, RTL,
failsafes, parameters, default streams -- is its personality (apps/sitl/personality, PX4 today). Both turn intent
into setpoint rows of the fleet arrays, which the fleet advances for all vehicles at once. Python runs only when a
message arrives for the vehicle, when one of its ramps finishes, and in ``tick`` (10 Hz, staggered over the fleet).
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.geo import LocalFrame
from flycam_sitl.adapters.mavlink.link import Link
from flycam_sitl.adapters.mavlink.params import ParamTable
from flycam_sitl.adapters.mavlink.statustext import StatustextSender
from flycam_sitl.adapters.mavlink.telemetry import Snapshot, StreamTable
from flycam_sitl.adapters.mavlink.telemetry_battery import DISCONNECTED, BatteryReading
from flycam_sitl.apps.sitl.arrays import FleetArrays
from flycam_sitl.apps.sitl.capabilities import CAPABILITIES
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router
from flycam_sitl.apps.sitl.capabilities.calibration import CalibrationCapability
from flycam_sitl.apps.sitl.capabilities.failure import FailureCapability
from flycam_sitl.apps.sitl.capabilities.mission import MissionCapability
from flycam_sitl.apps.sitl.capabilities.offboard import OffboardCapability
from flycam_sitl.apps.sitl.capabilities.peers import PeerCapability
from flycam_sitl.apps.sitl.failures import FailureType
from flycam_sitl.apps.sitl.personality.base import Personality
from flycam_sitl.apps.sitl.personality.px4.personality import PX4
from flycam_sitl.core.state import S_LANDED, VehicleState

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.battery import FleetBattery
    from flycam_sitl.apps.sitl.flight_log import FleetFlightLog

log = logging.getLogger("flycam_sitl.sitl")

REBOOT_GAP_S = 2.0  # s of sim time a rebooting vehicle is silent (PX4 SIH: first HEARTBEAT 2.2 s after launch)


class RateLimitedLog:
    """At most one line per key and period; says how many were suppressed."""

    def __init__(self, period: float = 2.0) -> None:
        self.period = period
        self._last: dict[str, tuple[float, int]] = {}

    def __call__(self, key: str, text: str) -> None:
        now = time.monotonic()
        last, suppressed = self._last.get(key, (-math.inf, 0))
        if now - last >= self.period:
            more = f" (+{suppressed} similar)" if suppressed else ""
            log.warning("%s%s", text, more)
            self._last[key] = (now, 0)
        else:
            self._last[key] = (last, suppressed + 1)


class Vehicle:
    def __init__(
        self,
        index: int,
        sysid: int,
        arrays: FleetArrays,
        streams: StreamTable,
        params: ParamTable,
        links: list[Link],
        clock: Callable[[], float],
        home_alt: float,
        personality: type[Personality] = PX4,
    ) -> None:
        self.index = index
        self.sysid = sysid
        self.arrays = arrays
        self.streams = streams
        self.params = params
        self.links = links  # [api, gcs] (gcs may be missing)
        self.clock = clock  # sim time (s)
        self.home_alt = home_alt
        self.local_frame = LocalFrame(0.0, 0.0, home_alt)  # replaced by the fleet with the real origin and spawn
        self.armed = False
        self.failsafe = False
        self.crashed = False  # set by the fleet's crash detector; cleared by a reboot
        self.isolated = False  # frozen by the fleet's isolation guard (isolation.py); cleared by a reboot
        self.boot_time = 0.0  # sim time of the (last) boot (the first one may precede sim t = 0: world clocks)
        self.clock_rate = 1.0  # boot-clock s per sim s (a drifting crystal; docs/world.md "Clocks and origins")
        #: None: the failsafe timers expire once sim AND wall time passed them; a number (the fleet's --speed): they
        #: count wall time x that, as real firmware counts real time (--failsafe-clock wall)
        self.failsafe_wall_rate: float | None = None
        self.offline_until = -math.inf  # sim time a reboot ends (silent until then)
        self.rebooting: set[int] = set()  # indices of rebooting vehicles (the fleet shares one set among all)
        self.crashes = 0
        self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
        self.battery: FleetBattery | None = None  # the fleet's batteries (apps/sitl/battery.py), set by the fleet
        self.armed_time = 0.0
        self.armed_total = 0.0
        self.has_flown = False
        self.landed_since = 0.0
        self.was_landed = True
        self.counts = {"ignored_target": 0, "bad_setpoint": 0}
        self.rlog = RateLimitedLog()
        self.texts = StatustextSender()  # STATUSTEXT chunk ids (adapters/mavlink/statustext.py)
        self.snapshot_fn: Callable[[], Snapshot] | None = None
        self.flight_log: FleetFlightLog | None = None  # the fleet's in-memory log (flight_log.py), set by the fleet
        self.on_reboot: list[Callable[[int], None]] = []  # called with the index when a reboot completes
        self.personality = personality(self)
        self.mode: enum.Enum = self.personality.initial_mode
        self.router = Router(sysid, counts=self.counts)
        caps = [cls(self) for cls in CAPABILITIES]
        for cap in caps:
            cap.register(self.router)
        self.mission_protocol = next(c for c in caps if isinstance(c, MissionCapability))
        self.mission = self.mission_protocol.store
        self.offboard = next(c for c in caps if isinstance(c, OffboardCapability))
        self.peers = next(c for c in caps if isinstance(c, PeerCapability))
        self.failure = next(c for c in caps if isinstance(c, FailureCapability))
        self._tickers = [c for c in caps if type(c).tick is not Capability.tick]  # 10 Hz timers (mission, logs, cal)
        self.calibration = next(c for c in caps if isinstance(c, CalibrationCapability))
        self._announced = self._status()

    # ================================================================ identity
    def _status(self) -> tuple[enum.Enum, bool | None, bool, bool, bool]:
        armed = self.armed if self.personality.announce_arming else None
        return (self.mode, armed, self.failsafe, self.crashed, self.personality.preflight_ok())

    @property
    def battery_remaining(self) -> int:
        """Remaining charge (%), -1 unknown (battery disconnected or no battery model)."""
        return -1 if self.battery is None else self.battery.remaining_pct(self.index)

    def battery_reading(self) -> BatteryReading:
        return DISCONNECTED if self.battery is None else self.battery.reading(self.index)

    @property
    def prearm_ok(self) -> bool:
        """Preflight checks passed and not crashed (SYS_STATUS PREARM_CHECK health)."""
        return not self.crashed and self.personality.preflight_ok()

    @property
    def gps_ok(self) -> bool:
        """No injected GPS-off failure (apps/sitl/failures.py)."""
        gps = self.failure.state.gps
        return gps is None or gps.kind is not FailureType.OFF

    def mission_current(self) -> mavlink.MAVLink_mission_current_message:
        return self.mission_protocol.current_message()

    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        return self.personality.heartbeat()

    def announce(self) -> None:
        """Send a HEARTBEAT at once when mode, arming (personality.announce_arming) or failsafe changed, where the
        autopilot does so
        (``Personality.heartbeat_on_change``; PX4 does not: its next 1 Hz HEARTBEAT shows the change)."""
        now = self._status()
        if now == self._announced:
            return
        self._announced = now
        msg = self.heartbeat()
        if self.flight_log is not None:
            self.flight_log.event(self.index, self.clock(), msg)
        if self.personality.heartbeat_on_change:
            for link in self.links:
                link.queue(msg)

    def say(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link that takes it (PX4: links with a ground station, capabilities/peers.py;
        ArduCopter: every link), and the log."""
        log.info("vehicle %d: %s", self.sysid, text)
        chunks = self.texts.build(severity, text)
        if self.flight_log is not None:
            for msg in chunks:
                self.flight_log.event(self.index, self.clock(), msg)
        for li, link in enumerate(self.links):
            if self._takes_statustext(li):
                for msg in chunks:
                    link.queue(msg)

    def _takes_statustext(self, link_index: int) -> bool:
        return not self.personality.statustext_to_gcs_only or self.peers.has_gcs(link_index)

    def warn(self, link_index: int, key: str, text: str) -> None:
        """A rate-limited log line and a STATUSTEXT warning to the link that caused it (if a GCS is on it)."""
        self.rlog(f"{self.sysid}:{key}", f"vehicle {self.sysid}: {text}")
        if self._takes_statustext(link_index):
            for msg in self.texts.build(mavlink.MAV_SEVERITY_WARNING, text):
                self.links[link_index].queue(msg)

    # ================================================================ messages
    def handle(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        if not self.offline:
            self.router.route(msg, link_index)

    @property
    def last_sp_sim(self) -> float:
        """Sim time of the last valid offboard setpoint (-inf: none yet)."""
        return self.offboard.last_sim

    def timer_elapsed(self, last_sim: float, last_wall: float) -> float:
        """Seconds a failsafe timer counts since (``last_sim``, ``last_wall``): the smaller of sim and wall time
        (by default: neither a speed-up nor a starved fleet fires it), or wall time x --speed (failsafe_wall_rate,
        --failsafe-clock wall: as real firmware, whose timers run on real time)."""
        wall = time.monotonic() - last_wall
        if self.failsafe_wall_rate is not None:
            return wall * self.failsafe_wall_rate
        return min(self.clock() - last_sim, wall)

    def setpoint_fresh(self) -> bool:
        return self.offboard.fresh()

    # ================================================================ arming and modes
    def arm(self, force: bool = False) -> int:
        if self.armed:
            return cmds.ACCEPTED
        refused = self.personality.arming_refused(force)
        if refused is not None:
            return refused
        self.armed = True
        self.failsafe = False
        self.armed_time = self.clock()
        self.has_flown = not self.landed()
        self.landed_since = self.clock()
        self.say(mavlink.MAV_SEVERITY_INFO, self.personality.arm_text)
        self.personality.apply_mode()
        return cmds.ACCEPTED

    def disarm(self, force: bool = False, why: str = "") -> int:
        """Disarm (refused in the air unless forced); every disarm goes through here (armed-time bookkeeping)."""
        if not self.armed:
            return cmds.ACCEPTED
        if not self.landed() and not force:
            self.say(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return cmds.DENIED
        self.armed_total += self.clock() - self.armed_time
        self.armed = False
        self.failsafe = False
        self.personality.on_disarmed()
        self.say(mavlink.MAV_SEVERITY_INFO, self.personality.disarm_statustext(why))
        self.personality.apply_mode()
        return cmds.ACCEPTED

    def set_mode(self, mode: enum.Enum) -> int:
        return self.personality.set_mode(mode)

    # ================================================================ crash and reboot
    @property
    def offline(self) -> bool:
        """Rebooting: sends nothing and answers nothing."""
        return self.index in self.rebooting

    def crash(self, descent: float, tilt_deg: float) -> None:
        """The fleet's crash detector saw a hard touchdown: motors stop, disarm, EMERGENCY until a reboot."""
        if self.crashed:
            return
        self.crashes += 1
        self.say(mavlink.MAV_SEVERITY_CRITICAL, f"Crash: {descent:.1f} m/s, {tilt_deg:.0f} deg; reboot to fly")
        self.disarm(True, "crash")
        self.crashed = True
        self.announce()

    def reboot(self) -> None:
        """Start a reboot (after the ACK is sent): silent for REBOOT_GAP_S, then ``finish_reboot`` in ``tick``."""
        self.offline_until = self.clock() + REBOOT_GAP_S
        self.rebooting.add(self.index)

    def finish_reboot(self) -> None:
        """Back on the ground at the spawn point (origin of the local frame), parameters kept, boot time now."""
        self.offline_until = -math.inf
        self.rebooting.discard(self.index)
        self.arrays.state.data[self.index] = VehicleState.on_ground(np.zeros((1, 3))).data[0]
        self.arrays.prev_v[self.index] = 0.0
        self.crashed = self.failsafe = self.armed = False
        self.has_flown = False
        self.was_landed = True
        self.boot_time = self.clock()
        off = self.offboard
        off.last_sim = off.last_wall = -math.inf
        off.last_target = None
        self.mode = self.personality.initial_mode
        self.personality.on_reboot()
        self.personality.apply_mode()
        for cb in self.on_reboot:
            cb(self.index)
        self.announce()

    # ================================================================ timers
    def landed(self) -> bool:
        return bool(self.arrays.state.data[self.index, S_LANDED] > 0.5)

    def on_ramp_done(self) -> None:
        self.personality.on_ramp_done()
        self.announce()

    def tick(self) -> None:
        """Timers at 10 Hz: landing detection, the personality's failsafes (battery included) and auto-disarm, landed
        state."""
        t = self.clock()
        if self.offline_until != -math.inf:
            if t >= self.offline_until:
                self.finish_reboot()
            return
        landed = self.landed()
        if self.armed:
            if not landed and self.was_landed:
                self.has_flown = True
            if landed and not self.was_landed:
                self.landed_since = t
                self.personality.on_touchdown()
            self.personality.tick(t, landed)
        self.personality.housekeeping(t)
        self.was_landed = landed
        self.landed_state = self.personality.landed_state(landed)
        for cap in self._tickers:
            cap.tick(t)
        self.announce()
