"""ArduCopter's flight behaviours in the SITL: GUIDED takeoff and targets, LAND's two speeds, RTL legs, BRAKE/LOITER
holds, DO_REPOSITION, DO_CHANGE_SPEED, CONDITION_YAW.

Speeds are shaped by a simple limiter until the core position-control envelope takes ArduPilot's limits: a move of
distance d runs its position reference on a trapezoidal profile (acceleration WPNAV_ACCEL, fed forward to the
controller) with a cruise speed of min(WPNAV_SPEED, SHAPE * sqrt(WPNAV_ACCEL * d)) horizontally and at most
WPNAV_SPEED_UP / _DN vertically (a 10 m GUIDED step peaks at ~3.7 m/s, as ArduCopter's jerk-limited S-curve does).
The profile is re-planned at the vehicle's 10 Hz tick; the core propagates the reference in between.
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
from flycam_sitl.apps.sitl.personality.base import Personality
from flycam_sitl.core import setpoint as spm
from flycam_sitl.core.setpoint import Mode

IDLE_THRUST_FRACTION = 0.1  # of hover thrust, armed on the ground (MOT_SPIN_ARM)
SHAPE = 0.7  # fraction of the triangular-profile peak sqrt(a d) a jerk-limited move reaches
TAKEOFF_FRACTION = 0.5  # takeoff climbs at this fraction of WPNAV_SPEED_UP (spool-up and the slow-down at the top)
MAX_ALTITUDE = 1000.0  # m above home
MAX_DISTANCE = 10_000.0  # m from home
LAND_Z = 0.5  # m below the ground: a landing reference ends under the ground so the vehicle settles on it
HOLD_MODES = (CopterMode.LOITER, CopterMode.BRAKE, CopterMode.STABILIZE, CopterMode.ALT_HOLD)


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


@dataclasses.dataclass
class Profile:
    """A shaped move of the position reference along the unit vector ``u`` to ``target``."""

    target: tuple[float, float, float]
    u: tuple[float, float, float]
    vmax: float  # m/s cruise
    accel: float  # m/s^2
    last_t: float  # sim time of the last re-plan


def _dot(a: object, u: tuple[float, float, float]) -> float:
    x = list(a)  # type: ignore[call-overload]
    return float(x[0] * u[0] + x[1] * u[1] + x[2] * u[2])


class ArduFlight(Personality):
    profile: Profile | None = None
    guided = Guided.HOLD
    rtl_phase = RtlPhase.START
    land_phase = LandPhase.HIGH
    loiter_until = 0.0
    speed_xy: float | None = None  # DO_CHANGE_SPEED overrides (m/s) until the next mode change
    speed_up: float | None = None
    speed_dn: float | None = None

    # ----------------------------------------------------------- helpers
    def _cms(self, name: str) -> float:
        return self.v.params[name] * 0.01

    def _limits(self) -> tuple[float, float, float]:
        p = self._cms
        return (self.speed_xy or p("WPNAV_SPEED"), self.speed_up or p("WPNAV_SPEED_UP"),
                self.speed_dn or p("WPNAV_SPEED_DN"))  # fmt: skip

    def _idle_on_ground(self) -> None:
        a, b = self.v.arrays, self.v.index
        a.idle(b, IDLE_THRUST_FRACTION * a.hover_thrust(b))

    def _reference(self) -> tuple[float, float, float]:
        """Where the position reference is (the vehicle's position if none is held)."""
        a, b = self.v.arrays, self.v.index
        row = a.setpoint.data[b]
        if row[spm.MODE] == Mode.POSITION:
            x = row[spm.X_D]
            return (float(x[0]), float(x[1]), float(x[2]))
        return a.position(b)

    def _move(self, target: tuple[float, float, float], xy_speed: float | None = None, yaw: float | None = None,
              start: tuple[float, float, float] | None = None, speed0: float = 0.0) -> None:  # fmt: skip
        """Move the reference from start (default: where it is) to target on the shaped profile."""
        a, b = self.v.arrays, self.v.index
        moving = start is None and self.profile is not None and bool(a.ramp_active[b])
        ref_vel = a.setpoint.data[b, spm.V_D].copy()
        start = self._reference() if start is None else start
        d = [t - s for t, s in zip(target, start, strict=True)]
        n = math.sqrt(sum(c * c for c in d))
        self.profile = None
        if n < 1e-3:
            a.hold(b, target, yaw)
            return
        cap_xy, up, dn = self._limits()
        cap_xy = xy_speed or cap_xy
        accel = max(self._cms("WPNAV_ACCEL"), 0.1)
        speed = max(SHAPE * math.sqrt(accel * n), 0.05)
        h = math.hypot(d[0], d[1])
        if h > 1e-6:
            speed = min(speed, cap_xy * n / h)
        if abs(d[2]) > 1e-6:
            speed = min(speed, (dn if d[2] > 0 else up) * n / abs(d[2]))
        u = (d[0] / n, d[1] / n, d[2] / n)
        if moving:  # a new target while moving: keep the reference's speed along the new direction
            speed0 = max(_dot(ref_vel, u), 0.0)
        a.ramp(b, start, target, max(speed0, 1e-3), yaw)
        self.profile = Profile(target, u, speed, accel, self.v.clock())
        self._shape(self.v.clock(), 0.1)

    def _shape(self, t: float, dt: float | None = None) -> None:
        """Re-plan the profile: accelerate to the cruise speed, cruise, brake to stop at the target."""
        p = self.profile
        a, b = self.v.arrays, self.v.index
        if p is None or not a.ramp_active[b]:
            self.profile = None
            return
        dt = max(t - p.last_t, 1e-3) if dt is None else dt
        p.last_t = t
        row = a.setpoint.data[b]
        r = _dot([p.target[k] - row[spm.X_D.start + k] for k in range(3)], p.u)
        s = max(_dot(row[spm.V_D], p.u), 1e-3)
        if r <= 0:
            return
        if s * s / (2.0 * p.accel) >= r - 0.5 * s * dt:
            acc = -s * s / (2.0 * r)  # stop exactly on the target
        elif s < p.vmax:
            acc = min(p.accel, (p.vmax - s) / dt)
        else:
            acc, s = 0.0, p.vmax
        row[spm.V_D] = (p.u[0] * s, p.u[1] * s, p.u[2] * s)
        row[spm.A_D] = (p.u[0] * acc, p.u[1] * acc, p.u[2] * acc)

    def _brake(self) -> None:
        """Decelerate at WPNAV_ACCEL to the stopping point and hold there, at the current altitude."""
        a, b = self.v.arrays, self.v.index
        x = a.position(b)
        vel = a.state.data[b, 3:6]
        speed = math.hypot(float(vel[0]), float(vel[1]))
        if speed < 0.2 or self.v.landed():
            a.hold(b, x, float(a.yaw_ref[b]))
            return
        dist = speed * speed / (2.0 * max(self._cms("WPNAV_ACCEL"), 0.1))
        stop = (x[0] + float(vel[0]) / speed * dist, x[1] + float(vel[1]) / speed * dist, x[2])
        self._move(stop, yaw=float(a.yaw_ref[b]), start=x, speed0=speed)

    def _set_mode_now(self, mode: CopterMode) -> None:
        self.v.mode = mode
        self.v.failsafe = False
        self.guided = Guided.HOLD
        self.rtl_phase = RtlPhase.START
        self.land_phase = LandPhase.HIGH
        self.speed_xy = self.speed_up = self.speed_dn = None

    def flying(self) -> bool:
        return not self.v.landed() or self.guided is Guided.TAKEOFF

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
        a, b = v.arrays, v.index
        x = a.position(b)
        self.guided = Guided.TAKEOFF
        speed = TAKEOFF_FRACTION * self._limits()[1]
        a.ramp(b, (x[0], x[1], min(x[2], 0.0)), (x[0], x[1], -alt), speed)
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
        if self.land_phase is LandPhase.HIGH and x[2] < low:
            fast = self._cms("LAND_SPEED_HIGH") or self._cms("WPNAV_SPEED_DN")
            v.arrays.ramp(v.index, x, (x[0], x[1], low), fast)
            return
        self.land_phase = LandPhase.LOW
        v.arrays.ramp(v.index, x, (x[0], x[1], LAND_Z), self._cms("LAND_SPEED"))

    def _rtl_step(self) -> None:
        v = self.v
        a, b = v.arrays, v.index
        x = self._reference()
        if self.rtl_phase is RtlPhase.START:
            if v.landed():
                self._idle_on_ground()
                return
            self.rtl_phase = RtlPhase.CLIMB
            a.ramp(b, a.position(b), (x[0], x[1], min(x[2], -self._cms("RTL_ALT"))), self._limits()[1])
        elif self.rtl_phase is RtlPhase.CLIMB:
            self.rtl_phase = RtlPhase.RETURN
            self._move((0.0, 0.0, x[2]), self._cms("RTL_SPEED") or None)
        elif self.rtl_phase is RtlPhase.RETURN:
            self.rtl_phase = RtlPhase.LOITER
            self.loiter_until = v.clock() + v.params["RTL_LOIT_TIME"] * 1e-3
        elif self.rtl_phase is RtlPhase.LOITER:
            self.rtl_phase = RtlPhase.LAND
            self._land_step()

    # ----------------------------------------------------- guided targets
    def accepts_setpoints(self) -> bool:
        return self.v.mode is CopterMode.GUIDED and self.v.armed and self.flying()

    def setpoint_timeout(self) -> float:
        return self.v.params["GUID_TIMEOUT"]

    def apply_setpoint(self, target: OffboardTarget) -> None:
        """Position-only targets fly there shaped (wpnav); position+velocity, velocity and acceleration targets are
        followed as given (velocity clamped to WPNAV_SPEED) and expire after GUID_TIMEOUT."""
        v = self.v
        if target.kind == KIND_POSITION and not target.has_velocity and not target.has_acceleration:
            self.guided = Guided.POSITION
            self._move(target.position, yaw=target.yaw)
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
        self._move(target, speed)
        return cmds.ACCEPTED

    def change_speed(self, c: Command) -> int:
        """DO_CHANGE_SPEED: param1 0/1 horizontal, 2 climb, 3 descent; param2 m/s (> 0)."""
        kind, speed = c.param(1), c.param(2)
        if not (math.isfinite(kind) and math.isfinite(speed) and 0.1 <= speed <= 20.0):
            return cmds.FAILED
        if kind in (0.0, 1.0):
            self.speed_xy = speed
        elif kind == 2.0:
            self.speed_up = speed
        elif kind == 3.0:
            self.speed_dn = speed
        else:
            return cmds.FAILED
        a, b = self.v.arrays, self.v.index
        if self.guided is Guided.POSITION and a.ramp_active[b]:
            t = a.ramp_target[b]
            self._move((float(t[0]), float(t[1]), float(t[2])), yaw=float(a.yaw_ref[b]))
        return cmds.ACCEPTED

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
        self.profile = None
        if v.mode is CopterMode.GUIDED and self.guided in (Guided.TAKEOFF, Guided.POSITION):
            self.guided = Guided.HOLD
        elif v.mode is CopterMode.RTL and self.rtl_phase in (RtlPhase.CLIMB, RtlPhase.RETURN):
            self._rtl_step()
        elif self.land_phase is LandPhase.HIGH and (v.mode is CopterMode.LAND or self.rtl_phase is RtlPhase.LAND):
            self.land_phase = LandPhase.LOW
            self._land_step()
