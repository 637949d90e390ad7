"""The PX4 personality: HEARTBEAT identity and mode numbering (adapters/mavlink/modes.py), mode rules, arming
checks, auto-disarm, the parameter table and default streams.

Flight behaviours (takeoff, land, RTL legs, goto) are in px4/flight.py, failsafes (offboard loss, preflight,
crash) in px4/failsafe.py, missions in px4/auto.py and px4/mission.py; this class combines them.
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.commands import Command
from flycam_sitl.adapters.mavlink.heartbeat import autopilot_version, heartbeat
from flycam_sitl.adapters.mavlink.modes import FlightMode, mode_from_custom, mode_from_main_sub
from flycam_sitl.adapters.mavlink.params import ParamSpec
from flycam_sitl.adapters.mavlink.telemetry import DEFAULT_RATES
from flycam_sitl.apps.sitl.parameters import airframe_specs
from flycam_sitl.apps.sitl.personality.px4.battery import battery_failsafe, battery_specs
from flycam_sitl.apps.sitl.personality.px4.envelope import PX4_ENVELOPE_MAP, envelope_specs
from flycam_sitl.apps.sitl.personality.px4.flight import RtlPhase
from flycam_sitl.apps.sitl.personality.px4.geofence import GEOFENCE_PARAMS
from flycam_sitl.apps.sitl.personality.px4.land_detector import LAND_DETECTOR_PARAMS, LandDetector
from flycam_sitl.apps.sitl.personality.px4.manual import MANUAL_PARAMS, PX4Manual
from flycam_sitl.apps.sitl.personality.px4.mission import MissionPhase
from flycam_sitl.apps.sitl.personality.px4.params import PX4_PARAMS
from flycam_sitl.apps.sitl.personality.px4.tasks import TASK_MODES, PX4Tasks
from flycam_sitl.core.airframe import Airframe

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

#: modes an arm on the ground leaves for Hold (selected while disarmed; a disarm goes to ``after_disarm``)
_FLIGHT_TASKS = (FlightMode.LAND, FlightMode.TAKEOFF, FlightMode.RTL, FlightMode.ORBIT, FlightMode.FOLLOW)


class PX4(PX4Manual, PX4Tasks):
    name = "px4"
    default_rates = DEFAULT_RATES
    envelope_map = PX4_ENVELOPE_MAP
    set_mode_receiver_ack = True  # mavlink_receiver forwards DO_SET_MODE and ACKs it; Commander ACKs it again
    heartbeat_on_change = False  # HEARTBEAT only in its 1 Hz stream (no extra one on a mode change)

    @staticmethod
    def param_specs(airframe: Airframe) -> list[ParamSpec]:
        own = {s.name for s in PX4_PARAMS}
        return (list(PX4_PARAMS) + MANUAL_PARAMS + GEOFENCE_PARAMS + LAND_DETECTOR_PARAMS
                + envelope_specs(airframe, own) + airframe_specs(airframe) + battery_specs(airframe))

    land_detector: LandDetector

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.land_detector = LandDetector()

    @property
    def initial_mode(self) -> enum.Enum:
        return FlightMode.HOLD

    def _mode(self) -> FlightMode:
        mode = self.v.mode
        assert isinstance(mode, FlightMode)
        return mode

    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        hb = heartbeat(self._mode(), self.v.armed, self.v.failsafe)
        hb.system_status = self.system_status(int(hb.system_status))
        return hb

    def autopilot_version(self) -> mavlink.MAVLink_autopilot_version_message:
        return autopilot_version(self.v.sysid, self.v.index + 1)

    # --------------------------------------------------------------- modes
    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> enum.Enum | None:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return mode_from_custom(custom_mode)

    def mode_from_command(self, c: Command) -> enum.Enum | None:
        """DO_SET_MODE: p1 base mode with CUSTOM_MODE_ENABLED, p2 PX4 main mode, p3 sub mode (NaN = 0)."""
        if not c.finite(1, 2) or not int(c.param(1)) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        sub = c.param(3) if math.isfinite(c.param(3)) else 0.0
        return mode_from_main_sub(int(c.param(2)), int(sub))

    def set_mode(self, mode: enum.Enum) -> int:
        v = self.v
        if mode is FlightMode.OFFBOARD and not v.setpoint_fresh():
            # PX4 acknowledges the command and stays in its mode (the mode request is evaluated later)
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
            return cmds.ACCEPTED
        if (refused := self.manual_mode_refused(mode)) is not None:
            return refused
        if mode is FlightMode.MISSION and not self.mission_runner.items():
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Mission rejected: no valid mission available")
            return cmds.DENIED
        if self.task_refused(mode):  # orbit, follow-me: armed and flying
            return cmds.TEMPORARILY_REJECTED
        if mode is FlightMode.TAKEOFF:
            if not v.armed:
                return cmds.TEMPORARILY_REJECTED
            return self.takeoff(v.params["MIS_TAKEOFF_ALT"])
        assert isinstance(mode, FlightMode)
        self.intend(mode)
        same = mode is v.mode and mode is not FlightMode.OFFBOARD
        if same and (not v.arrays.ramp_active[v.index] or mode in TASK_MODES):  # a flight task goes on
            return cmds.ACCEPTED
        self.leave_mission(mode)
        self._switch(mode)
        self.rtl_phase = RtlPhase.START
        self.apply_mode()
        return cmds.ACCEPTED

    def accepts_setpoints(self) -> bool:
        return self.v.mode is FlightMode.OFFBOARD and self.v.armed

    def setpoint_timeout(self) -> float:
        return self.v.params["COM_OF_LOSS_T"]

    # -------------------------------------------------------------- arming
    def arming_refused(self, force: bool) -> int | None:
        v = self.v
        if v.crashed:
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: vehicle crashed, reboot required")
            return cmds.DENIED
        if force:
            return None
        if not self.preflight_ok():
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: Resolve system health failures first")
            return cmds.TEMPORARILY_REJECTED
        if not v.landed():
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: not landed")
            return cmds.DENIED
        if (refused := self.geofence.arming_refused()) is not None:
            return refused
        if v.mode in _FLIGHT_TASKS:
            v.mode = FlightMode.HOLD
        if v.mode is FlightMode.OFFBOARD and not v.setpoint_fresh():
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: no offboard signal")
            return cmds.DENIED
        refused = self.manual_arming_refused()
        if refused is None:
            self.land_detector.reset(True)
        return refused

    def on_disarmed(self) -> None:
        """PX4's UserModeIntention::onDisarm: back to the last mode the user selected that allows arming (``intend``;
        e.g. Offboard after an RTL flown from Offboard, whether a command or a failsafe started the RTL)."""
        self.geofence.disarmed()
        self.leave_mission(FlightMode.HOLD)  # a mission in progress pauses (resumed from its item when re-armed)
        self.v.mode = self.after_disarm

    # -------------------------------------------------------------- timers
    def on_touchdown(self) -> None:
        landing_item = self.v.mode is FlightMode.MISSION and self.mission_runner.phase is MissionPhase.LAND
        if self.v.mode in (FlightMode.LAND, FlightMode.RTL) or landing_item:
            self._idle_on_ground()  # mc_pos_control: no thrust once on the ground (the land detector follows)
            self.mission_runner.touchdown()
            self.land_detector.auto_landing = True

    def tick(self, t: float, landed: bool) -> None:
        """Offboard loss (COM_OF_LOSS_T -> COM_OBL_RC_ACT, failsafe flag) and auto-disarm (COM_DISARM_LAND/_PRFLT)."""
        v = self.v
        battery_failsafe(self)  # COM_LOW_BAT_ACT (px4/battery.py)
        self.manual_tick(t)  # RC loss (NAV_RCL_ACT), stick modes
        self.position_loss()  # injected GPS failure
        self.geofence.tick()
        if v.mode is FlightMode.OFFBOARD and self.offboard_lost():
            self.offboard_failsafe()
        elif v.mode is FlightMode.MISSION:
            self.mission_runner.tick(t)
        self.task_tick(t)  # orbit, follow-me
        self.landing_tick(t)  # Land / RTL descent speeds, RTL_LAND_DELAY
        self.rtl_accept_tick()  # RTL's climb and return accepted on the vehicle's position (NAV_*_RAD)
        if v.mode is FlightMode.TAKEOFF and not landed and self.takeoff_reached():
            self.takeoff_done()
        detector = self.land_detector
        if detector.update(t, landed, v.params) and v.has_flown:
            v.say(mavlink.MAV_SEVERITY_INFO, "Landing detected")
        if not landed or not detector.landed:
            return
        if v.has_flown:
            delay = v.params["COM_DISARM_LAND"]  # Commander's auto-disarm: after the land detector's landed
            if delay > 0 and t - max(detector.landed_at, v.landed_since) >= delay:
                v.disarm(False, "auto disarm on land")
        else:
            delay = v.params["COM_DISARM_PRFLT"]
            if delay > 0 and t - v.armed_time >= delay and v.mode is not FlightMode.TAKEOFF:
                v.disarm(False, "auto preflight disarming")

    def landed_state(self, landed: bool) -> int:
        mode = self.v.mode
        phase = self.mission_runner.phase if mode is FlightMode.MISSION else None
        taking_off = mode is FlightMode.TAKEOFF or (phase is MissionPhase.TAKEOFF and self.v.armed)
        detector = self.land_detector
        if landed and self.v.armed and detector.touching_down:  # not yet landed for PX4's land detector
            auto = detector.auto_landing
            return int(mavlink.MAV_LANDED_STATE_LANDING if auto else mavlink.MAV_LANDED_STATE_IN_AIR)
        if landed and not taking_off:
            return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
        if taking_off:
            return int(mavlink.MAV_LANDED_STATE_TAKEOFF)
        if mode is FlightMode.LAND or (mode is FlightMode.RTL and self.rtl_phase is RtlPhase.LAND) or \
                phase is MissionPhase.LAND:
            return int(mavlink.MAV_LANDED_STATE_LANDING)
        return int(mavlink.MAV_LANDED_STATE_IN_AIR)
