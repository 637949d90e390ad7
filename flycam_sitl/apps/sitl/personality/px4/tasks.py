"""PX4's flight tasks that track something every tick: orbit (px4/orbit.py) and follow-me (px4/follow.py).

Part of the PX4 personality: the modes POSCTL.ORBIT and AUTO.FOLLOW_TARGET enter their task (apply_mode), the
10 Hz tick runs it, any other mode leaves it.
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING

from flycam_sitl.adapters.mavlink.commands import Command
from flycam_sitl.adapters.mavlink.follow import TargetFix
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.apps.sitl.personality.px4.auto import PX4Mission
from flycam_sitl.apps.sitl.personality.px4.follow import FollowTask
from flycam_sitl.apps.sitl.personality.px4.orbit import OrbitTask

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

#: modes that need the vehicle armed and in the air (PX4: they also prevent arming)
TASK_MODES = (FlightMode.ORBIT, FlightMode.FOLLOW)


class PX4Tasks(PX4Mission):
    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.orbit = OrbitTask(self)
        self.follow = FollowTask(self)
        self._last_tick = math.nan

    def orbit_command(self, c: Command) -> int:
        return self.orbit.command(c)

    def follow_target(self, fix: TargetFix) -> None:
        self.follow.on_fix(fix)

    def task_refused(self, mode: enum.Enum) -> bool:
        """An orbit or follow mode asked for while disarmed or on the ground."""
        return mode in TASK_MODES and (not self.v.armed or self.v.landed())

    def apply_mode(self) -> None:
        v = self.v
        flying = v.armed and not v.landed()
        if flying and v.mode is FlightMode.ORBIT:
            self.orbit.enter()
        elif flying and v.mode is FlightMode.FOLLOW:
            self.follow.enter()
        else:
            super().apply_mode()

    def task_tick(self, t: float) -> None:
        """From the personality's 10 Hz tick (armed)."""
        dt = t - self._last_tick if math.isfinite(self._last_tick) else 0.1
        self._last_tick = t
        if self.v.landed():
            if self.v.mode in TASK_MODES:  # e.g. an orbit centred on the ground: stop there, in Hold
                self._switch(FlightMode.HOLD)
                self.apply_mode()
            return
        if self.v.mode is FlightMode.ORBIT:
            self.orbit.tick(t)
        elif self.v.mode is FlightMode.FOLLOW:
            self.follow.tick(t, min(max(dt, 0.0), 1.0))
