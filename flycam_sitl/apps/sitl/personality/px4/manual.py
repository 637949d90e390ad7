"""PX4's stick-driven modes in the SITL: MANUAL_CONTROL -> POSCTL / ALTCTL, and the RC-loss failsafe.

After PX4's FlightTaskManualAcceleration / ManualAltitude (written independently, same parameters and defaults):

- POSCTL: pitch/roll sticks -> horizontal velocity in the heading frame up to MPC_VEL_MANUAL, reached at
  MPC_ACC_HOR_MAX; sticks centred -> the position is locked where the vehicle stopped.
- ALTCTL: pitch/roll sticks -> tilt up to MPC_MAN_TILT_MAX (an acceleration g tan(tilt), no horizontal velocity loop).
- both: throttle (MAVLink z 0..1000, 500 = centre, as PX4 reads it) -> climb rate up to MPC_Z_VEL_MAX_UP / _DN,
  centred -> altitude held; yaw stick -> yaw rate up to MPC_MAN_Y_MAX. Every stick has PX4's deadzone MPC_HOLD_DZ
  and expo (MPC_XY_MAN_EXPO, MPC_Z_MAN_EXPO, MPC_YAW_EXPO).

The commands go through the envelope stage (FleetArrays.manual). Once MANUAL_CONTROL arrives the vehicle has RC;
when it stops for COM_RC_LOSS_T while armed, NAV_RCL_ACT runs through ``failsafe_action``.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.manual import Sticks, expo_deadzone
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.adapters.mavlink.offboard import KIND_VELOCITY, OffboardTarget
from flycam_sitl.adapters.mavlink.params import INT32, REAL32, ParamSpec
from flycam_sitl.apps.sitl.personality.px4.failsafe import OffboardLossAction, PX4Failsafe

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

G = 9.81
MANUAL_MODES = (FlightMode.POSCTL, FlightMode.ALTCTL)
_MODE_NAMES = {FlightMode.POSCTL: "Position", FlightMode.ALTCTL: "Altitude"}
LOCK_SPEED = 0.3  # m/s: POSCTL locks the position once the vehicle has braked to this (sticks centred)
ARM_THROTTLE_MAX = 0.2  # PX4: arming in a climb-rate mode is denied with the throttle stick above this

MANUAL_PARAMS = [
    ParamSpec("COM_RC_LOSS_T", REAL32, 0.5, 0.0, 35.0, "manual control (RC) loss timeout (s)"),
    ParamSpec("NAV_RCL_ACT", INT32, 2, 0, 6, "manual control loss action: 0 disabled, 1 Hold, 2 Return, 3 Land, "
              "5 Terminate, 6 Disarm"),
    ParamSpec("COM_RCL_EXCEPT", INT32, 0, 0, 7, "manual control loss ignored in: bit 0 Mission, 1 Hold, 2 Offboard"),
    ParamSpec("MPC_VEL_MANUAL", REAL32, 10.0, 3.0, 20.0, "POSCTL horizontal speed at full stick (m/s)"),
    ParamSpec("MPC_MAN_Y_MAX", REAL32, 150.0, 0.0, 400.0, "yaw rate at full stick (deg/s)"),
    ParamSpec("MPC_MAN_TILT_MAX", REAL32, 35.0, 1.0, 70.0, "ALTCTL tilt at full stick (deg)"),
    ParamSpec("MPC_HOLD_DZ", REAL32, 0.1, 0.0, 1.0, "stick deadzone (fraction of full stick)"),
    ParamSpec("MPC_XY_MAN_EXPO", REAL32, 0.6, 0.0, 1.0, "horizontal stick expo (0 linear, 1 cubic)"),
    ParamSpec("MPC_Z_MAN_EXPO", REAL32, 0.6, 0.0, 1.0, "throttle stick expo (0 linear, 1 cubic)"),
    ParamSpec("MPC_YAW_EXPO", REAL32, 0.6, 0.0, 1.0, "yaw stick expo (0 linear, 1 cubic)"),
    ParamSpec("SYS_FAILURE_EN", INT32, 0, 0, 1, "1: MAV_CMD_INJECT_FAILURE is executed (0: DENIED)"),
]

#: NAV_RCL_ACT value -> failsafe action (0: disabled = a warning only)
_RCL_ACTIONS = {1: OffboardLossAction.HOLD, 2: OffboardLossAction.RETURN, 3: OffboardLossAction.LAND,
                5: OffboardLossAction.TERMINATE, 6: OffboardLossAction.DISARM}  # fmt: skip
_RCL_EXCEPT_BITS = {FlightMode.MISSION: 1, FlightMode.HOLD: 2, FlightMode.OFFBOARD: 4}
_ACTION_MODES = {OffboardLossAction.RETURN: FlightMode.RTL, OffboardLossAction.LAND: FlightMode.LAND}


@dataclass
class RcState:
    """The manual-control link of one vehicle: last sticks and arrival times, loss state, the stick modes' locks."""

    sticks: Sticks = field(default_factory=Sticks)
    last_sim: float = -math.inf  # sim time of the last valid MANUAL_CONTROL
    last_wall: float = -math.inf
    lost: bool = False  # the loss was handled (until the signal returns)
    resume: FlightMode | None = None  # the mode when the signal was lost
    last_step: float = 0.0  # sim time of the last stick-mode update
    velocity: tuple[float, float] = (0.0, 0.0)  # POSCTL horizontal velocity setpoint (NED, m/s)
    lock_xy: tuple[float, float] | None = None  # POSCTL position lock (sticks centred)
    lock_z: float | None = None  # altitude lock (throttle centred)

    def received(self, sticks: Sticks, now: float) -> None:
        self.sticks = sticks
        self.last_sim = now
        self.last_wall = time.monotonic()
        self.lost = False

    def reset_locks(self) -> None:
        self.velocity = (0.0, 0.0)
        self.lock_xy = None
        self.lock_z = None

    def ramp_velocity(self, vx: float, vy: float, max_step: float) -> tuple[float, float]:
        """Move the horizontal velocity setpoint toward (vx, vy) by at most ``max_step`` (m/s)."""
        dx, dy = vx - self.velocity[0], vy - self.velocity[1]
        n = math.hypot(dx, dy)
        if n > max_step > 0.0:
            dx, dy = dx * max_step / n, dy * max_step / n
        self.velocity = (self.velocity[0] + dx, self.velocity[1] + dy)
        if abs(self.velocity[0]) < 1e-3 and abs(self.velocity[1]) < 1e-3:
            self.velocity = (0.0, 0.0)
        return self.velocity


class PX4Manual(PX4Failsafe):
    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.rc = RcState()

    # ------------------------------------------------------------- inputs
    def manual_control(self, sticks: Sticks) -> None:
        """A valid MANUAL_CONTROL for this vehicle."""
        v = self.v
        lost = self.rc.lost
        self.rc.received(sticks, v.clock())
        if lost:
            self._rc_regained()
        if v.armed and v.mode in MANUAL_MODES:
            self._manual_step()

    def rc_available(self) -> bool:
        """MANUAL_CONTROL arrived within COM_RC_LOSS_T (sim or wall time)."""
        rc = self.rc
        return self.v.timer_elapsed(rc.last_sim, rc.last_wall) <= self.v.params["COM_RC_LOSS_T"]

    # --------------------------------------------------------------- rules
    def manual_mode_refused(self, mode: enum.Enum) -> int | None:
        """PX4 acknowledges POSCTL/ALTCTL without manual control and stays in its mode."""
        if isinstance(mode, FlightMode) and mode in MANUAL_MODES and not self.rc_available():
            self.v.say(mavlink.MAV_SEVERITY_CRITICAL, f"Switching to {_MODE_NAMES[mode]} is currently not available")
            return cmds.ACCEPTED
        return None

    def manual_arming_refused(self) -> int | None:
        v = self.v
        if v.mode not in MANUAL_MODES:
            return None
        if not self.rc_available():
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: manual control lost")
            return cmds.DENIED
        if self.rc.sticks.throttle > ARM_THROTTLE_MAX:
            v.say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: throttle above center")
            return cmds.DENIED
        return None

    def apply_mode(self) -> None:
        if self.v.armed and self.v.mode in MANUAL_MODES:
            self.rc.reset_locks()
            self._manual_step()
            return
        super().apply_mode()

    def on_reboot(self) -> None:
        super().on_reboot()
        self.rc = RcState()

    # --------------------------------------------------------------- timers
    def manual_tick(self, t: float) -> None:
        """10 Hz while armed: RC loss (only for RC received during this armed period), then the stick modes."""
        v = self.v
        if not self.rc.lost and self.rc.last_sim >= v.armed_time and not self.rc_available():
            self._rc_lost()
        elif v.mode in MANUAL_MODES:
            self._manual_step()

    def _rc_lost(self) -> None:
        v = self.v
        self.rc.lost = True
        self.rc.resume = v.mode if isinstance(v.mode, FlightMode) else None
        action = _RCL_ACTIONS.get(int(v.params["NAV_RCL_ACT"]))
        bit = _RCL_EXCEPT_BITS.get(v.mode, 0) if isinstance(v.mode, FlightMode) else 0
        excepted = bit & int(v.params["COM_RCL_EXCEPT"])
        if action is None or excepted:
            v.say(mavlink.MAV_SEVERITY_WARNING, "Manual control lost")
            return
        if _ACTION_MODES.get(action) is v.mode:
            return  # already returning / landing
        self.failsafe_action(action, f"Failsafe activated: manual control lost, {action.name.lower()}")

    def _rc_regained(self) -> None:
        """PX4 clears a Hold failsafe when the signal returns (back to the stick mode); Return and Land stay until
        the user changes mode."""
        v = self.v
        v.say(mavlink.MAV_SEVERITY_INFO, "Manual control regained")
        resume = self.rc.resume
        if v.armed and v.failsafe and v.mode is FlightMode.HOLD and resume in MANUAL_MODES:
            assert isinstance(resume, FlightMode)
            self._switch(resume)
            self.apply_mode()

    # ------------------------------------------------------------- sticks
    def _manual_step(self) -> None:
        """Turn the current sticks into the envelope command of POSCTL / ALTCTL."""
        v = self.v
        a, b, p, rc = v.arrays, v.index, v.params, self.rc
        s = rc.sticks if self.rc_available() else Sticks()
        t = v.clock()
        dt = min(max(t - rc.last_step, 0.0), 0.2)
        rc.last_step = t
        dz = p["MPC_HOLD_DZ"]
        climb = expo_deadzone(s.throttle, p["MPC_Z_MAN_EXPO"], dz)
        vz = -climb * (p["MPC_Z_VEL_MAX_UP"] if climb > 0.0 else p["MPC_Z_VEL_MAX_DN"])
        x = a.position(b)
        if v.landed() and vz >= 0.0:
            rc.reset_locks()
            self._idle_on_ground()
            return
        if vz != 0.0:
            rc.lock_z = None
        elif rc.lock_z is None:
            rc.lock_z = x[2]
        yaw_rate = math.radians(p["MPC_MAN_Y_MAX"]) * expo_deadzone(s.yaw, p["MPC_YAW_EXPO"], dz)
        fwd = expo_deadzone(s.pitch, p["MPC_XY_MAN_EXPO"], dz)
        right = expo_deadzone(s.roll, p["MPC_XY_MAN_EXPO"], dz)
        psi = a.yaw(b)
        north, east = math.cos(psi) * fwd - math.sin(psi) * right, math.sin(psi) * fwd + math.cos(psi) * right
        z_pos = rc.lock_z if rc.lock_z is not None else 0.0
        if v.mode is FlightMode.ALTCTL:
            n = math.hypot(north, east)
            acc = G * math.tan(math.radians(p["MPC_MAN_TILT_MAX"]) * min(n, 1.0)) / n if n > 0.0 else 0.0
            target = OffboardTarget(KIND_VELOCITY, position=(0.0, 0.0, z_pos), velocity=(0.0, 0.0, vz),
                                    acceleration=(acc * north, acc * east, 0.0), pos_used=(False, False, vz == 0.0),
                                    has_velocity=True, has_acceleration=True, yaw_rate=yaw_rate)  # fmt: skip
            a.manual(b, target, free_xy=True)
            return
        vel = rc.ramp_velocity(p["MPC_VEL_MANUAL"] * north, p["MPC_VEL_MANUAL"] * east, p["MPC_ACC_HOR_MAX"] * dt)
        lock = rc.lock_xy
        if vel == (0.0, 0.0) and lock is None and float(np.hypot(*a.state.v[b, :2])) < LOCK_SPEED:
            lock = rc.lock_xy = (x[0], x[1])
        elif vel != (0.0, 0.0):
            lock = rc.lock_xy = None
        locked = lock is not None
        target = OffboardTarget(KIND_VELOCITY, position=(lock[0], lock[1], z_pos) if lock else (0.0, 0.0, z_pos),
                                velocity=(vel[0], vel[1], vz), pos_used=(locked, locked, vz == 0.0),
                                has_velocity=True, yaw_rate=yaw_rate)  # fmt: skip
        a.manual(b, target, free_xy=False)
