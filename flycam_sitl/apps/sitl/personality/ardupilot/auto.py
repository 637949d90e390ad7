"""The AUTO hooks of the ArduCopter personality: the mode's entry rules, MAV_CMD_MISSION_START, MISSION_SET_CURRENT,
MISSION_CURRENT's state, and the flight primitives the mission runner (ardupilot/mission.py) flies with."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.copter_modes import CopterMode
from flycam_sitl.adapters.mavlink.mission import MISSION
from flycam_sitl.apps.sitl.personality.ardupilot.flight import ArduFlight, Guided, LandPhase, RtlPhase
from flycam_sitl.apps.sitl.personality.ardupilot.mission import ArduMissionRunner, AutoPhase

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle


class ArduAuto(ArduFlight):
    """AUTO on top of the GUIDED/LAND/RTL behaviours."""

    auto_landing = False  # a NAV_LAND descent of AUTO is running (or just touched down)

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.runner = ArduMissionRunner(self)

    def is_auto(self) -> bool:
        return self.v.mode is CopterMode.AUTO

    # ------------------------------------------------------- mode rules
    def auto_refused(self) -> str | None:
        """ModeAuto::init while armed: a mission beyond home, and on the ground a NAV_TAKEOFF first; None = allowed.
        Disarmed, ArduCopter allows every mode (the checks are ignored)."""
        v, r = self.v, self.runner
        if not v.armed:
            return None
        if not r.has_mission():
            return "init failed"
        if v.landed() and r.first_nav() != mavlink.MAV_CMD_NAV_TAKEOFF:
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Auto: Missing Takeoff Cmd")
            return "init failed"
        return None

    def _set_mode_now(self, mode: CopterMode) -> None:
        if self.v.mode is CopterMode.AUTO and mode is not CopterMode.AUTO:
            self.runner.pause()
        super()._set_mode_now(mode)
        self.auto_landing = False

    def _rtl_on(self) -> bool:
        return super()._rtl_on() or (self.is_auto() and self.rtl_phase is not RtlPhase.START)

    def _land_on(self) -> bool:
        return super()._land_on() or (self.is_auto() and self.auto_landing)

    # ------------------------------------------------------- mission hooks (Personality.mission_*)
    def mission_status(self) -> tuple[int, int]:
        return self.runner.status()

    def mission_changed(self, mission_type: int) -> None:
        """A new mission (or a clear) starts from item 1; flying AUTO, at once."""
        if mission_type != MISSION:
            return
        r = self.runner
        r.reset()
        if r.in_auto():
            r.start_or_resume()

    def mission_start(self, first: float, last: float) -> int:
        """MAV_CMD_MISSION_START: params must be 0 (ArduPilot 4.6 refuses a range); switch to AUTO, auto-arm, start
        or resume."""
        if any(math.isfinite(p) and p != 0.0 for p in (first, last)):
            return cmds.DENIED
        if self.set_mode(CopterMode.AUTO) != cmds.ACCEPTED:
            return cmds.FAILED
        r = self.runner
        if self.v.armed:
            r.auto_armed = True
            if r.phase in (AutoPhase.IDLE, AutoPhase.DONE):
                r.start_or_resume()
        return cmds.ACCEPTED

    def set_mission_current(self, seq: int) -> int:
        return cmds.ACCEPTED if self.runner.set_current(seq) else cmds.DENIED

    # ------------------------------------------------------- timers and rows
    def auto_tick(self, t: float) -> None:
        """10 Hz, armed: the runner while in AUTO; a GUIDED takeoff or being in the air auto-arms."""
        r = self.runner
        if self.guided is Guided.TAKEOFF or not self.v.landed():
            r.auto_armed = True
        if self.is_auto():
            r.tick(t)

    def auto_touchdown(self) -> None:
        if self.is_auto():
            self.runner.touchdown()

    def on_disarmed(self) -> None:
        self.runner.auto_armed = False
        self.runner.pause()

    def apply_mode(self) -> None:
        if self.v.armed and self.is_auto():
            self.runner.start_or_resume()
        else:
            super().apply_mode()

    # ------------------------------------------------------- primitives for the runner
    def reference(self) -> tuple[float, float, float]:
        return self._reference()

    def hold_or_idle(self, at: tuple[float, float, float] | None = None) -> None:
        """Idle on the ground, else hover at ``at`` (default: brake to the stopping point)."""
        v = self.v
        if v.landed():
            self._idle_on_ground()
        elif at is None:
            self._brake()
        else:
            self._move(at, yaw=float(v.arrays.yaw_ref[v.index]))

    def auto_climb(self, alt: float) -> None:
        self._climb(alt)

    def auto_move(self, target: tuple[float, float, float]) -> None:
        """A waypoint leg (NAV_WAYPOINT, NAV_LOITER_*, NAV_LAND's flight there): an AC_WPNav S-curve from the current
        destination, stopping at the target (reached once it is over and the vehicle within WPNAV_RADIUS)."""
        self._move(target, yaw=float(self.v.arrays.yaw_ref[self.v.index]), leg=True)

    def auto_land(self) -> None:
        self.auto_landing = True
        self.land_phase = LandPhase.HIGH
        self._land_step()

    def auto_rtl(self) -> None:
        self.rtl_phase = RtlPhase.START
        self._rtl_step()
