"""ArduCopter's flight behaviours in the SITL: GUIDED takeoff and targets, LAND's two speeds, RTL legs, BRAKE/LOITER
holds, DO_REPOSITION, DO_CHANGE_SPEED, CONDITION_YAW. Moves go through the envelope (ardupilot/moves.py).
"""

from __future__ import annotations

import dataclasses
import enum
import math

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.commands import Command
from flycam_sitl.adapters.mavlink.copter_modes import CopterMode
from flycam_sitl.adapters.mavlink.offboard import KIND_POSITION, OffboardTarget
from flycam_sitl.apps.sitl.personality.ardupilot.moves import LAND_Z, ArduMoves
from flycam_sitl.core import setpoint as spm

IDLE_THRUST_FRACTION = 0.1  # of hover thrust, armed on the ground (MOT_SPIN_ARM)
SPOOL_THRUST_FRACTION = 0.5  # of hover thrust while the take-off spools up (the vehicle stays on the ground)
#: s from an accepted NAV_TAKEOFF to the start of the climb: ArduCopter spools the motors up (MOT_SPOOL_TIME) and
#: raises the throttle until its land detector sees the climb; measured ~2.9 s to the first 5 cm on ArduCopter SITL
TAKEOFF_SPOOL_S = 2.6
MAX_ALTITUDE = 1000.0  # m above home
MAX_DISTANCE = 10_000.0  # m from home
LAND_HIGH_MIN = 0.5  # m above LAND_ALT_LOW for a LAND_SPEED_HIGH leg (shorter: straight to LAND_SPEED)
LAND_SWITCH_M = 0.5  # m above LAND_ALT_LOW where the vehicle changes to LAND_SPEED (a climb-rate change, no stop)


class Guided(enum.Enum):
    """What GUIDED is doing (ModeGuided's sub-modes)."""

    HOLD = 0  # holding the last destination or stopping point
    TAKEOFF = 1
    POSITION = 2  # flying to a position target (shaped)
    VELOCITY = 3  # velocity/acceleration target, kept GUID_TIMEOUT after the last


class RtlPhase(enum.Enum):
    START = 0
    CLIMB = 1  # to RTL_ALT if lower
    RETURN = 2  # home at RTL_SPEED / WPNAV_SPEED
    LOITER = 3  # RTL_LOIT_TIME over home
    LAND = 4  # as LAND


class LandPhase(enum.Enum):
    HIGH = 0  # LAND_SPEED_HIGH (or WPNAV_SPEED_DN) down to LAND_ALT_LOW
    LOW = 1  # LAND_SPEED to the ground


class ArduFlight(ArduMoves):
    guided = Guided.HOLD
    rtl_phase = RtlPhase.START
    land_phase = LandPhase.HIGH
    loiter_until = 0.0
    rtl_landed = False  # an RTL landed and disarmed (HEARTBEAT base_mode 81 until the next mode change)
    rtl_z = 0.0  # NED z of RTL's return leg (RTL_ALT, or higher if the vehicle was higher)
    rtl_blended = False  # RTL's climb and return are one envelope command (the climb a fast waypoint)
    takeoff_at = math.inf  # clock of the end of the take-off spool-up (then the climb to takeoff_alt starts)
    takeoff_alt = 0.0

    # ----------------------------------------------------------- helpers
    def _idle_on_ground(self) -> None:
        a, b = self.v.arrays, self.v.index
        a.idle(b, IDLE_THRUST_FRACTION * a.hover_thrust(b))

    def _set_mode_now(self, mode: CopterMode) -> None:
        self.v.mode = mode
        self.v.failsafe = False
        self.rtl_landed = False
        self.guided = Guided.HOLD
        self.rtl_phase = RtlPhase.START
        self.land_phase = LandPhase.HIGH
        self.speed_xy = self.speed_up = self.speed_dn = None

    def flying(self) -> bool:
        return not self.v.landed() or self.guided is Guided.TAKEOFF

    def _rtl_on(self) -> bool:
        """RTL is running (the RTL mode; AUTO's NAV_RETURN_TO_LAUNCH too, ardupilot/auto.py)."""
        return self.v.mode is CopterMode.RTL

    def _land_on(self) -> bool:
        """A LAND descent is running (the LAND mode, RTL's last leg; AUTO's NAV_LAND too)."""
        return self.v.mode is CopterMode.LAND or self.rtl_phase is RtlPhase.LAND

    def _climb(self, alt: float) -> None:
        """Take off vertically to ``alt`` m above home: the position controller's command model at WPNAV_SPEED_UP,
        WPNAV_ACCEL_Z, PSC_JERK_Z (a smooth stop at the altitude, no overshoot of the reference)."""
        a, b = self.v.arrays, self.v.index
        x = a.position(b)
        self.takeoff_at = math.inf
        self._move((x[0], x[1], -alt), start=(x[0], x[1], min(x[2], 0.0)), guided=True)

    def _takeoff_tick(self) -> None:
        """10 Hz: the spool-up is over, climb."""
        if self.guided is Guided.TAKEOFF and self.v.clock() >= self.takeoff_at:
            self._climb(self.takeoff_alt)

    # ------------------------------------------------------------ takeoff
    def takeoff_command(self, c: Command) -> int:
        """param7 = altitude above home (m); GUIDED, armed and landed, else FAILED; NaN: DENIED (real ArduCopter
        SITL crashes on it)."""
        v = self.v
        alt = c.param(7)
        if not math.isfinite(alt):
            v.say(mavlink.MAV_SEVERITY_WARNING, "Takeoff: altitude not finite, refused")
            return cmds.DENIED
        if v.mode is not CopterMode.GUIDED or not v.armed or not v.landed() or not (0.0 < alt <= MAX_ALTITUDE):
            return cmds.FAILED
        self.guided = Guided.TAKEOFF
        self.takeoff_at, self.takeoff_alt = v.clock() + TAKEOFF_SPOOL_S, alt
        v.arrays.idle(v.index, SPOOL_THRUST_FRACTION * v.arrays.hover_thrust(v.index))
        return cmds.ACCEPTED

    # --------------------------------------------------------- land, RTL
    def land(self) -> int:
        return self.set_mode(CopterMode.LAND)

    def return_to_launch(self) -> int:
        return self.set_mode(CopterMode.RTL)

    def _land_step(self) -> None:
        v = self.v
        if v.landed():
            self._idle_on_ground()
            return
        x = self._reference() if self.rtl_phase is RtlPhase.LAND else v.arrays.position(v.index)
        low = -self._cms("LAND_ALT_LOW")
        if self.land_phase is LandPhase.HIGH and x[2] < low - LAND_HIGH_MIN:
            # a climb-rate descent: aimed at the ground, changed to LAND_SPEED near LAND_ALT_LOW by _land_tick
            fast = self._cms("LAND_SPEED_HIGH") or self._cms("WPNAV_SPEED_DN")
            self._ramp_z(x, (x[0], x[1], LAND_Z), fast)
            return
        self.land_phase = LandPhase.LOW
        self._ramp_z(x, (x[0], x[1], LAND_Z), self._cms("LAND_SPEED"))

    def _land_tick(self) -> None:
        """10 Hz: a LAND_SPEED_HIGH descent changes to LAND_SPEED LAND_SWITCH_M above LAND_ALT_LOW; RTL's climb is
        complete when its S-curve leg is (half way through the corner into the return), the return, its S-curve
        over, once the vehicle is within WPNAV_RADIUS of home's point at the return altitude (AC_WPNav
        reached_wp_destination)."""
        v = self.v
        if self._land_on() and self.land_phase is LandPhase.HIGH and v.arrays.ramp_active[v.index]:
            if -v.arrays.position(v.index)[2] <= self._cms("LAND_ALT_LOW") + LAND_SWITCH_M:
                self.land_phase = LandPhase.LOW
                self._land_step()
        elif (self._rtl_on() and self.rtl_phase is RtlPhase.RETURN and not v.arrays.ramp_active[v.index]
              and self._at_wp_destination()):  # fmt: skip
            self._rtl_step()
        elif (self._rtl_on() and self.rtl_phase is RtlPhase.CLIMB and self.rtl_blended
              and v.arrays.envelope.first_leg_done(v.index)):  # fmt: skip
            self._rtl_step()  # the climb is complete half way through the corner (AC_WPNav's fast waypoint)

    def _rtl_step(self) -> None:
        v = self.v
        a, b = v.arrays, v.index
        x = self._reference()
        home = (0.0, 0.0, self.rtl_z)
        if self.rtl_phase is RtlPhase.START:
            if v.landed():
                self._idle_on_ground()
                return
            self.rtl_phase = RtlPhase.CLIMB
            self.rtl_z = min(x[2], -self._cms("RTL_ALT"))
            here, climb = a.position(b), (x[0], x[1], self.rtl_z)
            # ModeRTL: the climb is a fast waypoint with the return as its next leg (AC_WPNav blends the corner)
            self.rtl_blended = bool(a.envelope.enabled[b])
            if self.rtl_blended:
                self._move((0.0, 0.0, self.rtl_z), self._rtl_speed(), start=here, leg=True, via=climb)
            else:
                self._move(climb, start=here, leg=True)
        elif self.rtl_phase is RtlPhase.CLIMB:
            self.rtl_phase = RtlPhase.RETURN
            if not self.rtl_blended:
                self._move(home, self._rtl_speed(), leg=True)
        elif self.rtl_phase is RtlPhase.RETURN:
            self.rtl_phase = RtlPhase.LOITER
            self.loiter_until = v.clock() + v.params["RTL_LOIT_TIME"] * 1e-3
        elif self.rtl_phase is RtlPhase.LOITER:
            self.rtl_phase = RtlPhase.LAND
            self._land_step()
            return
        if not a.ramp_active[b] and (self.rtl_phase is RtlPhase.CLIMB or (
                self.rtl_phase is RtlPhase.RETURN and self._at_wp_destination())):  # fmt: skip
            self._rtl_step()  # already at RTL_ALT / over home: next leg at once

    def _rtl_speed(self) -> float | None:
        return self._cms("RTL_SPEED") or None

    # ----------------------------------------------------- guided targets
    def accepts_setpoints(self) -> bool:
        return self.v.mode is CopterMode.GUIDED and self.v.armed and self.flying()

    def setpoint_timeout(self) -> float:
        return self.v.params["GUID_TIMEOUT"]

    def apply_setpoint(self, target: OffboardTarget) -> None:
        """Position-only targets fly there shaped (wpnav); position+velocity, velocity and acceleration targets are
        followed as given (velocity clamped to WPNAV_SPEED) and expire after GUID_TIMEOUT."""
        v = self.v
        self.braking = False
        if target.kind == KIND_POSITION and not target.has_velocity and not target.has_acceleration:
            self.guided = Guided.POSITION
            self._move(target.position, yaw=target.yaw, guided=True)
            return
        cap = self._limits()[0]
        speed = math.sqrt(sum(c * c for c in target.velocity))
        if speed > cap:
            k = cap / speed
            vel = target.velocity
            target = dataclasses.replace(target, velocity=(vel[0] * k, vel[1] * k, vel[2] * k))
        self.guided = Guided.VELOCITY if target.kind != KIND_POSITION else Guided.POSITION
        v.arrays.offboard(v.index, target, bool(v.params["FC_SP_PROPAGATE"]))

    def reposition(self, c: Command) -> int:
        """DO_REPOSITION (COMMAND_INT only, as ArduCopter): fly to lat/lon/alt in GUIDED (switching to it if param2
        has MAV_DO_REPOSITION_FLAGS_CHANGE_MODE); armed and flying, else FAILED."""
        v = self.v
        if not c.is_int:
            return cmds.UNSUPPORTED
        if not v.armed or not self.flying():
            return cmds.FAILED
        if v.mode is not CopterMode.GUIDED:
            if not (math.isfinite(c.param(2)) and int(c.param(2)) & 1):
                return cmds.FAILED
            self._set_mode_now(CopterMode.GUIDED)
        x = v.arrays.position(v.index)
        alt = c.param(7)
        if math.isnan(alt):
            down = x[2]
        else:
            relative = c.frame not in (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL)
            down = -alt if relative else v.home_alt - alt
        target = v.local_frame.to_local(c.param(5), c.param(6), v.home_alt)[:2] + (down,)
        if not (math.hypot(target[0], target[1]) <= MAX_DISTANCE and -MAX_ALTITUDE <= down <= 0.0):
            return cmds.DENIED
        speed = c.param(1) if math.isfinite(c.param(1)) and c.param(1) > 0 else None
        self.guided = Guided.POSITION
        self._move(target, speed, guided=True)
        return cmds.ACCEPTED

    def change_speed(self, c: Command) -> int:
        """DO_CHANGE_SPEED: param1 0/1 horizontal, 2 climb, 3 descent; param2 m/s (> 0)."""
        if not self.set_speed(c.param(1), c.param(2)):
            return cmds.FAILED
        a, b = self.v.arrays, self.v.index
        if self.guided is Guided.POSITION and a.ramp_active[b]:
            t = a.ramp_target[b]
            self._move((float(t[0]), float(t[1]), float(t[2])), yaw=float(a.yaw_ref[b]), guided=True)
        return cmds.ACCEPTED

    def set_speed(self, kind: float, speed: float) -> bool:
        """Speed override (also a mission's DO_CHANGE_SPEED): kind 0/1 horizontal, 2 climb, 3 descent; m/s."""
        if not (math.isfinite(kind) and math.isfinite(speed) and 0.1 <= speed <= 20.0):
            return False
        if kind in (0.0, 1.0):
            self.speed_xy = speed
        elif kind == 2.0:
            self.speed_up = speed
        elif kind == 3.0:
            self.speed_dn = speed
        else:
            return False
        return True

    def condition_yaw(self, c: Command) -> int:
        """CONDITION_YAW: param1 angle (deg), param3 direction (-1 ccw, 1 cw), param4 1 = relative; GUIDED flying."""
        v = self.v
        angle, direction, relative = c.param(1), c.param(3), c.param(4)
        if not (v.mode is CopterMode.GUIDED and v.armed and self.flying()) or not math.isfinite(angle):
            return cmds.FAILED
        a, b = v.arrays, v.index
        if relative == 1.0:
            sign = -1.0 if direction == -1.0 else 1.0
            yaw = float(a.yaw_ref[b]) + sign * math.radians(angle)
        else:
            yaw = math.radians(angle)
        yaw = math.remainder(yaw, 2 * math.pi)
        a.yaw_ref[b] = yaw
        a.yaw_rate_active[b] = False
        a.setpoint.data[b, spm.B1_D] = (math.cos(yaw), math.sin(yaw), 0.0)
        a.setpoint.data[b, spm.B1_D_DOT] = 0.0
        return cmds.ACCEPTED

    # ------------------------------------------------------- mode -> row
    def apply_mode(self) -> None:
        v = self.v
        if not v.armed:
            v.arrays.idle(v.index, 0.0)
            return
        mode = v.mode
        if mode is CopterMode.LAND:
            self._land_step()
        elif mode is CopterMode.RTL:
            self._rtl_step()
        elif v.landed() and self.guided is not Guided.TAKEOFF:
            self._idle_on_ground()
        elif mode is CopterMode.GUIDED and self.guided is not Guided.HOLD:
            pass  # a takeoff, a target or a velocity is already written
        else:
            self._brake()

    def on_ramp_done(self) -> None:
        v = self.v
        if v.mode is CopterMode.GUIDED and self.guided in (Guided.TAKEOFF, Guided.POSITION):
            self.guided = Guided.HOLD
        elif self._rtl_on() and (self.rtl_phase is RtlPhase.CLIMB
                                 or (self.rtl_phase is RtlPhase.RETURN and self._at_wp_destination())):
            self._rtl_step()  # the climb is a fast waypoint (done with its S-curve); the return needs the radius too
        elif self.land_phase is LandPhase.HIGH and self._land_on():
            self.land_phase = LandPhase.LOW
            self._land_step()
