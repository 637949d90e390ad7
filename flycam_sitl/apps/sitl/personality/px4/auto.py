"""The mission hooks of the PX4 personality (Personality.mission_*): AUTO.MISSION entered, left, started, pointed at
an item, and a new mission replacing the old one; the flying itself is px4_mission.MissionRunner."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.fence import FENCE
from flycam_sitl.adapters.mavlink.mission import MISSION
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.apps.sitl.personality.px4.failsafe import PX4Failsafe
from flycam_sitl.apps.sitl.personality.px4.flight import RtlPhase
from flycam_sitl.apps.sitl.personality.px4.geofence import GeofenceMonitor
from flycam_sitl.apps.sitl.personality.px4.mission import MissionRunner

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle


class PX4Mission(PX4Failsafe):
    """The mission hooks of the PX4 personality (Personality.mission_*)."""

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.mission_runner = MissionRunner(self)
        self.geofence = GeofenceMonitor(self)

    def hold_or_idle(self, at: tuple[float, float, float] | None = None) -> None:
        """Idle on the ground, else hold at ``at`` (default: where the vehicle is)."""
        v = self.v
        if v.landed():
            self._idle_on_ground()
        else:
            v.arrays.hold(v.index, at, float(v.arrays.yaw_ref[v.index]))

    def mission_rtl(self) -> None:
        self._switch(FlightMode.RTL)
        self.rtl_phase = RtlPhase.START
        self.apply_mode()

    def mission_status(self) -> tuple[int, int]:
        return self.mission_runner.status()

    def mission_changed(self, mission_type: int) -> None:
        """An upload or clear completed: the new mission replaces the old one at once, also in flight; a new fence
        is enforced at once."""
        if mission_type == FENCE:
            self.geofence.reload()
        if mission_type != MISSION:
            return
        r = self.mission_runner
        r.reset()
        if r.flying():
            r.fly()
        r.announce()

    def mission_start(self, first: float, last: float) -> int:
        """MAV_CMD_MISSION_START: from item ``first`` (NaN or out of range: the current one), in AUTO.MISSION."""
        r = self.mission_runner
        n = len(r.items())
        if n == 0:
            self.v.say(mavlink.MAV_SEVERITY_CRITICAL, "Mission rejected: no valid mission available")
            return cmds.DENIED
        if math.isfinite(first) and 0 <= int(first) < n:
            r.seq = int(first)
            r.complete = False
        if r.flying():
            r.fly()
            return cmds.ACCEPTED
        return self.set_mode(FlightMode.MISSION)

    # ------------------------------------------------------- the mode's part of the personality's decisions
    def apply_mode(self) -> None:
        if self.v.armed and self.v.mode is FlightMode.MISSION:
            self.mission_runner.fly()
        else:
            super().apply_mode()

    def leave_mission(self, mode: FlightMode) -> None:
        """Before a mode change or a disarm: leaving AUTO.MISSION pauses the mission (resume continues)."""
        if self.v.mode is FlightMode.MISSION and mode is not FlightMode.MISSION:
            self.mission_runner.pause()

    def set_mission_current(self, seq: int) -> int:
        r = self.mission_runner
        if not 0 <= seq < len(r.items()):
            return cmds.DENIED
        r.seq = seq
        r.complete = False
        if r.flying():
            r.fly()
        r.announce()
        return cmds.ACCEPTED
