"""Riding out what happens under a running agent: a silent vehicle link and a vehicle that reboots (or whose SITL
process restarts on the same ports).

- Link silent (:func:`link_ok`): no telemetry for LINK_LOST_S wall seconds -> no ticks, no setpoints (the autopilot's
  offboard-loss failsafe holds the vehicle); logged once, then every LINK_LOG_S while it lasts; logged again when it
  is back (the agent then takes the vehicle back from the failsafe: agent.py ``_resume_after_link_loss``).
- Reboot (:class:`BootWatch`): the vehicle's boot time goes back (time_boot_ms of LOCAL_POSITION_NED restarting; the
  vehicle clock resetting on any stamp is the first sign, then the agent waits for a fresh position). A reboot (
  MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: ~2 s of silence, then on the ground at the spawn point, disarmed, in its initial
  mode) and a restarted SITL look the same on the wire; the agent re-runs its start-up (or stays on the ground when
  the mission says ``on_reboot = "hold"``).
"""

from __future__ import annotations

import enum
import logging
import math

from flycam_sitl.adapters.mavlink.client.clock import BOOT_BACK_S
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.apps.agent import phases as ph
from flycam_sitl.apps.agent.phases import TickState

log = logging.getLogger("flycam_sitl.agent")

LINK_LOST_S = 1.0  # wall seconds without telemetry -> "vehicle link lost" (setpoints have stopped already)


class BootEvent(enum.Enum):
    NONE = "none"
    PENDING = "pending"  # the vehicle clock went back, no fresh position yet: do not tick on the stale one
    REBOOTED = "rebooted"  # a fresh position stamped before the newest one seen: the vehicle restarted


class BootWatch:
    """The vehicle's boot time, from the position stamps (``Telemetry.t_boot``, the current boot's time) and the
    vehicle clock's reset count."""

    def __init__(self) -> None:
        self.last_t = -math.inf  # newest position stamp seen (s of the current boot)
        self.before = 0.0  # the newest stamp before the last reboot
        self.reboots = 0
        self._resets = 0
        self._pending = False

    def update(self, t: float, clock_resets: int) -> BootEvent:
        if clock_resets != self._resets:
            self._resets = clock_resets
            self._pending = True
        if t < self.last_t - BOOT_BACK_S:
            self.before, self.last_t = self.last_t, t
            self._pending = False
            self.reboots += 1
            return BootEvent.REBOOTED
        if self._pending:
            if t <= self.last_t:
                return BootEvent.PENDING
            self._pending = False  # the position went on forward: only another stamp jumped
        self.last_t = max(self.last_t, t)
        return BootEvent.NONE


def link_ok(agent_id: int, link: VehicleLink, st: TickState, now_w: float) -> bool:
    """False while the telemetry is silent (no ticks, no setpoints: the autopilot's failsafe holds); logs the loss
    after LINK_LOST_S and then every LINK_LOG_S (outcome: retry, i.e. keep listening), and the link coming back."""
    age = link.link_age(now_w)
    if age > LINK_LOST_S:
        if not st.lost_logged:
            log.warning("agent %d: vehicle link lost; setpoints stopped (the autopilot's failsafe takes over)",
                        agent_id)  # fmt: skip
            st.lost_logged = True
            st.lost_since = now_w - age
            st.lost.start(now_w)
        elif st.lost.expired(now_w):
            log.warning(st.lost.message(agent_id, now_w, f"telemetry {age:.1f} s old, {ph.vehicle_values(link.tm)}"))
            st.lost.start(now_w)
        return False
    if st.lost_logged:
        log.info("agent %d: vehicle link back after %.1f s", agent_id, now_w - st.lost_since)
        st.lost_logged = False
        st.link_back_wall = now_w
    return True
