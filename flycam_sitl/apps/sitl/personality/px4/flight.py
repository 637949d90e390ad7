"""PX4's flight behaviours in the SITL: takeoff, land, RTL legs, goto (DO_REPOSITION) and what each mode holds.

Part of the PX4 personality (personality/px4/personality.py), kept apart so that file stays the identity and the rules.
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.commands import Command
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.apps.sitl.personality.base import Personality
from flycam_sitl.apps.sitl.personality.px4.navigator_params import NavigatorParams
from flycam_sitl.apps.sitl.personality.px4.rtl import descent_speed, return_altitude

if TYPE_CHECKING:
    from flycam_sitl.adapters.config.world import WorldSpec
    from flycam_sitl.apps.sitl.vehicle import Vehicle

IDLE_THRUST_FRACTION = 0.1  # of hover thrust, armed on the ground
MAX_ALTITUDE = 1000.0  # m above home for takeoff and goto targets
MAX_DISTANCE = 10_000.0  # m from home for goto targets
TAKEOFF_MIN_HEIGHT = 0.2  # m: a setpoint this far above a landed vehicle takes off (FlightTask::_checkTakeoff)
LAND_Z = 0.5  # m below the ground: a landing reference ends under the ground so the vehicle settles on it

#: the modes PX4 cannot arm in (ModeUtil/mode_requirements.cpp, mode_req_prevent_arming): a user's switch to one of them
#: (or to Takeoff) is not remembered as the mode to return to after a disarm (UserModeIntention::change)
PREVENTS_ARMING = (FlightMode.LAND, FlightMode.RTL, FlightMode.ORBIT, FlightMode.FOLLOW, FlightMode.TAKEOFF)


class RtlPhase(enum.Enum):
    """The legs of PX4's RTL, in order."""

    START = 0  # not begun (RTL entered; landed: nothing to do)
    CLIMB = 1  # straight up to the return altitude (px4/rtl.py) if lower, at MPC_Z_V_AUTO_UP
    RETURN = 2  # fly home at MPC_XY_CRUISE
    DESCEND = 4  # down to RTL_DESCEND_ALT over home, then wait RTL_LAND_DELAY
    LAND = 3  # descend on home, slowing down near the ground (MPC_LAND_ALT1/2, MPC_LAND_SPEED)


class PX4Flight(Personality):
    rtl_phase = RtlPhase.START
    takeoff_target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rtl_alt = 0.0  # m above home: the return altitude of this RTL
    rtl_descended = math.inf  # sim time RTL reached RTL_DESCEND_ALT over home
    goto_after_climb: tuple[tuple[float, float, float], float, float | None] | None = None  # (target, speed, yaw)
    after_disarm = FlightMode.HOLD  # PX4's _nav_state_after_disarming: the mode a disarm switches to

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        params = vehicle.params
        self.navigator = NavigatorParams(params["MIS_TAKEOFF_ALT"])  # its parameter lag (navigator_params.py)
        params.on_change.append(
            lambda _name, _value: self.navigator.changed(params["MIS_TAKEOFF_ALT"], vehicle.clock())
        )

    def configure(self, world: WorldSpec) -> None:
        self.navigator.interval_s = world.px4_param_interval_s

    # ----------------------------------------------------------- helpers
    def _idle_on_ground(self) -> None:
        a, b = self.v.arrays, self.v.index
        a.idle(b, IDLE_THRUST_FRACTION * a.hover_thrust(b))

    def leave_mission(self, mode: FlightMode) -> None:
        """Before a switch to ``mode``: a running mission pauses (px4/auto.py); nothing without missions."""
        return None

    def _switch(self, mode: FlightMode) -> None:
        self.v.mode = mode
        self.v.failsafe = False
        self.goto_after_climb = None

    def intend(self, mode: FlightMode) -> None:
        """A mode change PX4's commander takes as the user's intention (UserModeIntention::change: a mode command
        or SET_MODE, Takeoff finishing into Hold, DO_REPOSITION), as opposed to a failsafe's: the last such mode
        that allows arming is the one a disarm returns to (``after_disarm``; Hold until the first)."""
        if mode not in PREVENTS_ARMING:
            self.after_disarm = mode

    # ------------------------------------------------------------ takeoff
    def takeoff_command(self, c: Command) -> int:
        """param7 = altitude AMSL (NaN: MIS_TAKEOFF_ALT above home), param4 = yaw deg (NaN: keep)."""
        v = self.v
        alt_amsl = c.param(7)
        default = math.isnan(alt_amsl)
        if default:
            rel = self.navigator.refresh(v.clock())  # the navigator's copy of MIS_TAKEOFF_ALT
        elif math.isfinite(alt_amsl):
            rel = alt_amsl - v.home_alt
        else:
            return cmds.DENIED
        if not (0.1 <= rel <= MAX_ALTITUDE):
            return cmds.DENIED
        yaw = c.param(4)
        if not math.isnan(yaw) and not math.isfinite(yaw):
            return cmds.DENIED
        if not v.armed:
            return cmds.TEMPORARILY_REJECTED
        if default:
            v.say(mavlink.MAV_SEVERITY_INFO, f"Using default takeoff altitude: {rel:.1f} m")
        return self.takeoff(rel, math.radians(yaw) if math.isfinite(yaw) else None)

    def takeoff(self, rel_alt: float, yaw: float | None = None) -> int:
        v = self.v
        a, b = v.arrays, v.index
        x = a.position(b)
        self._switch(FlightMode.TAKEOFF)
        v.say(mavlink.MAV_SEVERITY_INFO, f"Takeoff to {rel_alt:.1f} m")
        self.takeoff_target = (x[0], x[1], -rel_alt)
        self.takeoff_climb(self.takeoff_target, yaw)
        return cmds.ACCEPTED

    def takeoff_climb(self, target: tuple[float, float, float], yaw: float | None = None) -> None:
        """Climb from here to ``target`` as PX4's takeoff does (NAV_TAKEOFF and a mission's takeoff alike): at
        MPC_TKO_SPEED; from the ground, mc_pos_control's Takeoff first (COM_SPOOLUP_TIME after arming, the climb
        speed ramped over MPC_TKO_RAMP_T, the takeoff acceleration below MPC_LAND_ALT1)."""
        v = self.v
        a, b = v.arrays, v.index
        x = a.position(b)
        start = (x[0], x[1], min(x[2], 0.0))
        on_ground = v.landed()
        a.ramp(b, start, target, v.params["MPC_TKO_SPEED"], yaw)
        if on_ground:
            self._lift_off(start)

    def _lift_off(self, start: tuple[float, float, float]) -> None:
        """The AUTO move just written starts on the ground: mc_pos_control's Takeoff (spool-up until
        COM_SPOOLUP_TIME after arming, then the climb speed ramped over MPC_TKO_RAMP_T)."""
        v = self.v
        a, b = v.arrays, v.index
        if a.envelope.active(b):
            spool_left = v.params["COM_SPOOLUP_TIME"] - (v.clock() - v.armed_time)
            a.envelope.start_takeoff(b, v.params["MPC_TKO_RAMP_T"], spool_left, start[2] - v.params["MPC_LAND_ALT1"])

    def takeoff_reached(self, target: float | None = None) -> bool:
        """PX4's navigator: a multicopter takeoff (NAV_TAKEOFF, a mission's takeoff item) is reached on altitude
        alone, NAV_MC_ALT_RAD below the target (half the takeoff altitude when that is smaller). ``target``: NED z,
        default the NAV_TAKEOFF's."""
        v = self.v
        z = self.takeoff_target[2] if target is None else target
        accept = v.params["NAV_MC_ALT_RAD"]
        if -z < accept:
            accept = -z / 2.0
        return v.arrays.position(v.index)[2] < z + accept

    # --------------------------------------------------------- land, RTL
    def land(self) -> int:
        return self.set_mode(FlightMode.LAND)

    def return_to_launch(self) -> int:
        return self.set_mode(FlightMode.RTL)

    def _land_here(self) -> None:
        v = self.v
        if v.landed():
            self._idle_on_ground()
            return
        x = v.arrays.position(v.index)
        self._descend(x, (x[0], x[1], LAND_Z))
        v.say(mavlink.MAV_SEVERITY_INFO, "Landing at current position")

    def _descend(self, start: tuple[float, float, float], target: tuple[float, float, float]) -> None:
        """An AUTO descent whose speed limit follows the altitude (``landing_tick``)."""
        v = self.v
        v.arrays.ramp(v.index, start, target, self._descent_limit())

    def _descent_limit(self) -> float:
        v = self.v
        return descent_speed(-v.arrays.position(v.index)[2], v.params)

    def landing_tick(self, t: float) -> None:
        """10 Hz: an AUTO landing's (Land, RTL's descent and landing) descent speed follows the altitude; RTL waits
        RTL_LAND_DELAY over home before landing (< 0: for ever)."""
        v = self.v
        rtl = v.mode is FlightMode.RTL
        if rtl and self.rtl_phase is RtlPhase.DESCEND and not v.arrays.ramp_active[v.index]:
            delay = v.params["RTL_LAND_DELAY"]
            if delay >= 0 and t - self.rtl_descended >= delay:
                self._rtl_land()
        if (rtl and self.rtl_phase in (RtlPhase.DESCEND, RtlPhase.LAND)) or v.mode is FlightMode.LAND:
            env = v.arrays.envelope
            if env.active(v.index) and v.arrays.ramp_active[v.index]:
                env.command.speed_dn[v.index] = min(self._descent_limit(), v.params["MPC_Z_VEL_MAX_DN"])

    def rtl_accept_tick(self) -> None:
        """RTL's legs accepted on the vehicle's position, as PX4's navigator does, whatever the trajectory still has
        to fly: the climb once within NAV_MC_ALT_RAD of the return altitude (on altitude alone; the rest of the climb
        happens on the way home), the return leg once within NAV_ACC_RAD of home horizontally and NAV_MC_ALT_RAD of
        the return altitude (the descent or landing then starts while the vehicle still brakes over home)."""
        v = self.v
        if v.mode is not FlightMode.RTL or self.rtl_phase not in (RtlPhase.CLIMB, RtlPhase.RETURN):
            return
        x = v.arrays.position(v.index)
        alt_rad = v.params["NAV_MC_ALT_RAD"]
        if self.rtl_phase is RtlPhase.CLIMB:
            reached = -x[2] >= self.rtl_alt - alt_rad
        else:
            reached = abs(-x[2] - self.rtl_alt) <= alt_rad and math.hypot(x[0], x[1]) <= v.params["NAV_ACC_RAD"]
        if reached:
            self._rtl_step()

    def _rtl_land(self) -> None:
        v = self.v
        self.rtl_phase = RtlPhase.LAND  # descend on the home position (the reference, not where the vehicle lags)
        x = v.arrays.position(v.index)
        self._descend((0.0, 0.0, x[2]), (0.0, 0.0, LAND_Z))
        v.say(mavlink.MAV_SEVERITY_INFO, "RTL: land at destination")

    def _rtl_step(self) -> None:
        """Start the next RTL leg: climb to the return altitude (cone, px4/rtl.py) if lower, fly home at
        MPC_XY_CRUISE, descend to RTL_DESCEND_ALT, land after RTL_LAND_DELAY."""
        v = self.v
        a, b = v.arrays, v.index
        x = a.position(b)
        phase = self.rtl_phase
        if phase is RtlPhase.START:
            if v.landed():
                self._idle_on_ground()
                return
            alt = return_altitude(math.hypot(x[0], x[1]), -x[2], v.params)
            self.rtl_alt = alt
            v.say(mavlink.MAV_SEVERITY_INFO, f"RTL: start return at {math.ceil(v.home_alt + alt)} m "
                                             f"({math.ceil(alt)} m above destination)")  # fmt: skip
            if alt > -x[2] + 0.05:
                self.rtl_phase = RtlPhase.CLIMB
                a.ramp(b, x, (x[0], x[1], -alt), v.params["MPC_Z_V_AUTO_UP"])
            else:
                self.rtl_phase = RtlPhase.CLIMB
                self._rtl_step()
        elif phase is RtlPhase.CLIMB:
            self.rtl_phase = RtlPhase.RETURN
            a.ramp(b, x, (0.0, 0.0, -self.rtl_alt), v.params["MPC_XY_CRUISE"])
        elif phase is RtlPhase.RETURN and v.params["RTL_LAND_DELAY"] == 0:
            self._rtl_land()  # no wait over home: straight into the landing (PX4 reports LANDING from here)
        elif phase is RtlPhase.RETURN:
            down = -min(v.params["RTL_DESCEND_ALT"], self.rtl_alt)
            self.rtl_phase = RtlPhase.DESCEND
            self.rtl_descended = math.inf
            if x[2] < down - 0.05:
                self._descend((0.0, 0.0, x[2]), (0.0, 0.0, down))
            else:
                self.on_ramp_done()
        elif phase is RtlPhase.DESCEND:
            self.rtl_descended = v.clock()
            a.hold(b, (0.0, 0.0, min(x[2], -0.5)), float(a.yaw_ref[b]))

    # --------------------------------------------------------------- goto
    def reposition(self, c: Command) -> int:
        """DO_REPOSITION (MAVSDK goto_location): fly in a straight line to lat/lon/alt (AMSL; above home for the
        relative/terrain frames of COMMAND_INT), then hold there (mode AUTO.LOITER). Armed on the ground too, as PX4's
        navigator takes it whenever armed: a point above the vehicle takes off (mc_pos_control's Takeoff: the setpoint
        is above), here straight up to the point's altitude and then on to it (PX4 climbs on the synchronised line),
        one at ground level leaves it on the ground."""
        v = self.v
        if not v.armed:
            return cmds.TEMPORARILY_REJECTED
        a, b = v.arrays, v.index
        x = a.position(b)
        alt = c.param(7)
        if math.isnan(alt):
            down = x[2]
        elif math.isfinite(alt):
            relative = c.is_int and c.frame != mavlink.MAV_FRAME_GLOBAL_INT and c.frame != mavlink.MAV_FRAME_GLOBAL
            down = -alt if relative else v.home_alt - alt
        else:
            return cmds.DENIED
        target = v.local_frame.to_local(c.param(5), c.param(6), v.home_alt)[:2] + (down,)
        if not (math.hypot(target[0], target[1]) <= MAX_DISTANCE and -MAX_ALTITUDE <= down <= 0.0):
            return cmds.DENIED
        speed = c.param(1) if math.isfinite(c.param(1)) and 0.1 <= c.param(1) <= 20.0 else v.params["MPC_XY_CRUISE"]
        yaw = math.radians(c.param(4)) if math.isfinite(c.param(4)) else None
        self._switch(FlightMode.HOLD)
        self.intend(FlightMode.HOLD)
        if not v.landed():
            a.ramp(b, x, target, speed, yaw)
        elif x[2] - down > TAKEOFF_MIN_HEIGHT:  # above the vehicle: take off to its altitude, then fly there
            self.takeoff_climb((x[0], x[1], down), yaw)
            self.goto_after_climb = (target, speed, yaw)
        else:
            self._idle_on_ground()
        return cmds.ACCEPTED

    # ------------------------------------------------------- mode -> row
    def apply_mode(self) -> None:
        v = self.v
        a, b = v.arrays, v.index
        if not v.armed:
            a.idle(b, 0.0)
            return
        mode = v.mode
        if mode is FlightMode.OFFBOARD:
            target = v.offboard.last_target
            if target is not None:
                a.offboard(b, target, bool(v.params["FC_SP_PROPAGATE"]))
            else:
                a.hold(b)
        elif mode is FlightMode.LAND:
            self._land_here()
        elif mode is FlightMode.RTL:
            self._rtl_step()
        elif mode is FlightMode.TAKEOFF:
            pass  # the takeoff ramp is already written
        elif v.landed():  # HOLD, POSCTL, READY
            self._idle_on_ground()
        else:
            a.hold(b)

    def takeoff_done(self) -> None:
        """TAKEOFF -> Hold (PX4: AUTO.LOITER at the takeoff point, so the climb goes on to its altitude)."""
        v = self.v
        self._switch(FlightMode.HOLD)
        self.intend(FlightMode.HOLD)  # Commander: mission_result finished in Takeoff -> the user intends Hold
        v.arrays.hold(v.index, self.takeoff_target, float(v.arrays.yaw_ref[v.index]))
        v.say(mavlink.MAV_SEVERITY_INFO, "Takeoff complete, holding")

    def on_ramp_done(self) -> None:
        v = self.v
        if v.mode is FlightMode.TAKEOFF:
            self.takeoff_done()
        elif v.mode is FlightMode.HOLD and self.goto_after_climb is not None:  # a goto from the ground: climbed
            target, speed, yaw = self.goto_after_climb
            self.goto_after_climb = None
            v.arrays.ramp(v.index, v.arrays.position(v.index), target, speed, yaw)
        elif v.mode is FlightMode.RTL and self.rtl_phase in (RtlPhase.CLIMB, RtlPhase.RETURN, RtlPhase.DESCEND):
            self._rtl_step()
