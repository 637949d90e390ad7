"""PX4's failsafes in the SITL: offboard-signal loss (COM_OF_LOSS_T, COM_OBL_RC_ACT and the fallback chain without
RC), the preflight window (system_status UNINIT, arming refused) and crashes (EMERGENCY until a reboot).

Part of the PX4 personality; PX4's failsafe framework (src/modules/commander/failsafe) picks an action per
condition and falls back when the action cannot run: the position, altitude and manual modes need RC, and the SITL
has none, so they become Return, as on a real PX4 without RC.
"""

from __future__ import annotations

import enum

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.apps.sitl.personality.px4.flight import PX4Flight, RtlPhase

#: s after COM_OF_LOSS_T until PX4 SIH reacts (commander and failsafe update rates): measured 1.25-2.07 s in all
FAILSAFE_LATENCY_S = 0.25
#: s of sim time after boot (and after a reboot) before the preflight checks pass (PX4 SIH: 3.2 s after the first
#: HEARTBEAT; shorter here so that tests and fleets do not wait)
PREFLIGHT_S = 1.0
#: s with the GPS off before the position estimate is invalid (PX4: EKF2_NOAID_TOUT, 5 s of dead reckoning)
POSITION_LOSS_S = 5.0
_NEEDS_POSITION = (FlightMode.HOLD, FlightMode.MISSION, FlightMode.RTL, FlightMode.TAKEOFF, FlightMode.OFFBOARD,
                   FlightMode.POSCTL)  # fmt: skip


class OffboardLossAction(enum.IntEnum):
    """COM_OBL_RC_ACT values."""

    POSITION = 0
    ALTITUDE = 1
    MANUAL = 2
    RETURN = 3
    LAND = 4
    HOLD = 5
    TERMINATE = 6
    DISARM = 7


_NEEDS_RC = (OffboardLossAction.POSITION, OffboardLossAction.ALTITUDE, OffboardLossAction.MANUAL)
_MODE_OF = {
    OffboardLossAction.RETURN: FlightMode.RTL,
    OffboardLossAction.LAND: FlightMode.LAND,
    OffboardLossAction.HOLD: FlightMode.HOLD,
    OffboardLossAction.POSITION: FlightMode.POSCTL,  # with RC only (loss_action)
    OffboardLossAction.ALTITUDE: FlightMode.ALTCTL,
    OffboardLossAction.MANUAL: FlightMode.ALTCTL,  # no MANUAL (stabilized) mode here: the nearest stick mode
}


def loss_action(value: float, rc_available: bool = False) -> OffboardLossAction:
    """The action PX4 takes on offboard loss for a COM_OBL_RC_ACT value (the RC modes fall back to Return)."""
    try:
        action = OffboardLossAction(int(value))
    except ValueError:
        action = OffboardLossAction.RETURN
    if action in _NEEDS_RC and not rc_available:
        return OffboardLossAction.RETURN
    return action


class PX4Failsafe(PX4Flight):
    def on_reboot(self) -> None:
        self.rtl_phase = RtlPhase.START
        self.after_disarm = FlightMode.HOLD

    def rc_available(self) -> bool:
        """Manual control (RC) is present (personality/px4/manual.py); the RC loss actions need it."""
        return False

    def preflight_ok(self) -> bool:
        return self.v.clock() - self.v.boot_time >= PREFLIGHT_S

    def system_status(self, normal: int) -> int:
        """HEARTBEAT system_status: EMERGENCY after a crash, UNINIT before the preflight checks pass."""
        if self.v.crashed:
            return int(mavlink.MAV_STATE_EMERGENCY)
        if not self.preflight_ok():
            return int(mavlink.MAV_STATE_UNINIT)
        return normal

    def offboard_lost(self) -> bool:
        """No valid setpoint for COM_OF_LOSS_T plus PX4's reaction time, in sim and in wall time (or in wall time
        alone: --failsafe-clock wall, Vehicle.timer_elapsed)."""
        v = self.v
        limit = v.params["COM_OF_LOSS_T"] + FAILSAFE_LATENCY_S
        off = v.offboard
        return v.timer_elapsed(off.last_sim, off.last_wall) > limit

    def offboard_failsafe(self) -> None:
        """COM_OBL_RC_ACT: switch to Return / Land / Hold, or terminate / disarm (the vehicle falls)."""
        action = loss_action(self.v.params["COM_OBL_RC_ACT"], self.rc_available())
        self.failsafe_action(action, f"Failsafe activated: no offboard signal, {action.name.lower()}")

    def position_loss(self) -> None:
        """An injected GPS-off failure outlasting POSITION_LOSS_S: the modes that need a position fail safe, as PX4
        (POSCTL with RC -> ALTCTL, else Land; PX4 descends without position, the SITL still lands in place)."""
        v = self.v
        state = v.failure.state
        if state.position_lost or state.gps_off_for(v.clock()) < POSITION_LOSS_S:
            return
        state.position_lost = True
        if v.mode not in _NEEDS_POSITION or v.landed():
            return
        if v.mode is FlightMode.POSCTL and self.rc_available():
            self.failsafe_action(OffboardLossAction.ALTITUDE, "Failsafe activated: no global position, altitude")
        else:
            self.failsafe_action(OffboardLossAction.LAND, "Failsafe activated: no global position, land")

    def failsafe_action(self, action: OffboardLossAction, text: str) -> None:
        """Take one of PX4's failsafe actions (any failsafe: offboard loss, battery, geofence, RC loss...) after a
        critical STATUSTEXT: switch to Return / Land / Hold with the failsafe flag, or terminate / disarm (the
        vehicle falls). The RC-needing actions must already be resolved (``loss_action``)."""
        v = self.v
        v.say(mavlink.MAV_SEVERITY_CRITICAL, text)
        mode = _MODE_OF.get(action)
        if mode is None:
            why = "flight termination" if action is OffboardLossAction.TERMINATE else "failsafe"
            v.disarm(True, why)
            v.failsafe = True
            return
        self.leave_mission(mode)
        self._switch(mode)
        self.rtl_phase = RtlPhase.START
        self.apply_mode()
        v.failsafe = True
