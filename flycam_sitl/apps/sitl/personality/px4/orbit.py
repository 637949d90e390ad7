"""PX4's orbit mode (POSCTL.ORBIT, MAV_CMD_DO_ORBIT) in the SITL, after PX4's FlightTaskOrbit (written independently).

DO_ORBIT: param1 radius (m; the sign is the direction, > 0 clockwise seen from above), param2 tangential speed
(m/s), param3 ORBIT_YAW_BEHAVIOUR, param5/6 centre lat/lon, param7 centre altitude AMSL; NaN keeps the current
value (entering the mode: radius 1 m, 1 m/s, centre = where the vehicle is, yaw MC_ORBIT_YAW_MOD). As PX4, the
radius is clamped to [1, MC_ORBIT_RAD_MAX], the speed to 10 m/s and to sqrt(2 m/s^2 * radius) (centripetal limit).

The vehicle first flies (an AUTO trajectory at MPC_XY_CRUISE) to the nearest point of the circle at the centre's
altitude; within 2 m of the circle and NAV_MC_ALT_RAD of its altitude it orbits as PX4: every tick a horizontal velocity
(tangent plus radial correction) and the centripetal acceleration go to the fleet's envelope as an extrapolated
velocity+acceleration setpoint with the altitude held (``OrbitTask._circle``). ORBIT_EXECUTION_STATUS at 2 Hz.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.commands import Command
from flycam_sitl.adapters.mavlink.geo import offset_to_latlon
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.adapters.mavlink.offboard import KIND_POSITION, OffboardTarget

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.personality.px4.flight import PX4Flight

Vec3 = tuple[float, float, float]

RADIUS_MIN = 1.0  # m (PX4 FlightTaskOrbit)
SPEED_MAX = 10.0  # m/s
ACC_MAX = 2.0  # m/s^2: centripetal limit v^2 < a r
ON_CIRCLE_XY = 2.0  # m: horizontal acceptance of the circle
MAX_DISTANCE = 10_000.0  # m from home for the centre
MAX_ALTITUDE = 1000.0  # m above home
STATUS_PERIOD = 0.5  # s: ORBIT_EXECUTION_STATUS at 2 Hz


class OrbitYaw(enum.IntEnum):
    """ORBIT_YAW_BEHAVIOUR."""

    FRONT_TO_CENTRE = 0
    HOLD_INITIAL = 1
    UNCONTROLLED = 2
    FRONT_TANGENT = 3
    RC_CONTROLLED = 4  # no RC here: as uncontrolled
    UNCHANGED = 5


class OrbitPhase(enum.Enum):
    APPROACH = 0  # flying to the circle
    CIRCLE = 1  # on it


@dataclass
class OrbitState:
    centre: Vec3 = (0.0, 0.0, 0.0)  # local NED
    radius: float = RADIUS_MIN
    velocity: float = 1.0  # signed: > 0 clockwise
    yaw: OrbitYaw = OrbitYaw.FRONT_TO_CENTRE
    initial_heading: float = 0.0
    phase: OrbitPhase = OrbitPhase.APPROACH
    last_status: float = -math.inf


def sanitize(radius: float, velocity: float, radius_max: float) -> tuple[float, float]:
    """PX4's limits: radius in [1, MC_ORBIT_RAD_MAX], |v| <= 10 m/s and v^2 < 2 r (the speed gives way)."""
    r = min(max(radius, RADIUS_MIN), max(radius_max, RADIUS_MIN))
    v = min(max(velocity, -SPEED_MAX), SPEED_MAX)
    if v * v >= ACC_MAX * r:
        v = math.copysign(math.sqrt(ACC_MAX * r), v)
    return r, v


def track(p: PX4Flight, pos: Vec3, vel: Vec3, acc: Vec3, yaw: float | None, yaw_rate: float | None) -> None:
    """A flight task's setpoint: position + velocity (+ acceleration) feed-forward, extrapolated between ticks, through
    the envelope (as an offboard position setpoint is)."""
    t = OffboardTarget(KIND_POSITION, pos, vel, acc, (True, True, True), True, True, yaw, yaw_rate)
    p.v.arrays.offboard(p.v.index, t, True)


def _bad(x: float) -> bool:
    """Neither NaN (unset) nor finite."""
    return not math.isnan(x) and not math.isfinite(x)


class OrbitTask:
    def __init__(self, personality: PX4Flight) -> None:
        self.p = personality
        self.s = OrbitState()

    # ------------------------------------------------------------- entry
    def enter(self) -> None:
        """Orbit mode entered (DO_SET_MODE or DO_ORBIT): PX4's defaults around where the vehicle is."""
        v = self.p.v
        x = v.arrays.position(v.index)
        r, vel = sanitize(RADIUS_MIN, 1.0, v.params["MC_ORBIT_RAD_MAX"])
        heading = v.arrays.yaw(v.index)
        self.s = OrbitState(x, r, vel, self._default_yaw(), heading)
        self._approach()

    def _default_yaw(self) -> OrbitYaw:
        try:
            return OrbitYaw(int(self.p.v.params["MC_ORBIT_YAW_MOD"]))
        except ValueError:
            return OrbitYaw.FRONT_TO_CENTRE

    def command(self, c: Command) -> int:
        """MAV_CMD_DO_ORBIT: DENIED for unusable parameters, TEMPORARILY_REJECTED unless flying, else ACCEPTED."""
        v = self.p.v
        if any(_bad(c.param(i)) for i in (1, 2, 3, 5, 6, 7)) or (math.isfinite(c.param(2)) and c.param(2) < 0):
            return cmds.DENIED
        yaw = c.param(3)
        if math.isfinite(yaw) and int(yaw + 0.5) not in OrbitYaw._value2member_map_:
            return cmds.DENIED
        centre = self._centre(c)
        if centre is None:
            return cmds.DENIED
        if not v.armed or v.landed():
            return cmds.TEMPORARILY_REJECTED
        if v.mode is not FlightMode.ORBIT:
            result = self.p.set_mode(FlightMode.ORBIT)
            if result != cmds.ACCEPTED:
                return result
        self._apply(c, centre, yaw)
        return cmds.ACCEPTED

    def _centre(self, c: Command) -> Vec3 | None:
        """The commanded centre (NaN lat/lon: keep; NaN alt: keep); None if out of range."""
        v = self.p.v
        n, e, d = self.s.centre if v.mode is FlightMode.ORBIT else v.arrays.position(v.index)
        lat, lon, alt = c.param(5), c.param(6), c.param(7)
        if math.isfinite(lat) and math.isfinite(lon):
            if abs(lat) > 90 or abs(lon) > 180:
                return None
            n, e, _ = v.local_frame.to_local(lat, lon, v.home_alt)
        if math.isfinite(alt):
            d = v.home_alt - alt
        if math.hypot(n, e) > MAX_DISTANCE or not -MAX_ALTITUDE <= d <= 0.0:
            return None
        return (n, e, d)

    def _apply(self, c: Command, centre: Vec3, yaw: float) -> None:
        s, v = self.s, self.p.v
        clockwise = s.velocity > 0
        radius, speed = s.radius, abs(s.velocity)
        if math.isfinite(c.param(1)):
            clockwise = c.param(1) > 0
            radius = abs(c.param(1))
        if math.isfinite(c.param(2)):
            speed = c.param(2)
        s.radius, s.velocity = sanitize(radius, speed if clockwise else -speed, v.params["MC_ORBIT_RAD_MAX"])
        if math.isfinite(yaw):
            mode = OrbitYaw(int(yaw + 0.5))
            if mode is not OrbitYaw.UNCHANGED:
                s.yaw = mode
            elif s.phase is not OrbitPhase.CIRCLE:
                s.yaw = self._default_yaw()
        s.initial_heading = v.arrays.yaw(v.index)
        s.centre = centre
        if not self._on_circle():
            self._approach()

    # ------------------------------------------------------------ flying
    def _on_circle(self) -> bool:
        v, s = self.p.v, self.s
        x = v.arrays.position(v.index)
        d = math.hypot(x[0] - s.centre[0], x[1] - s.centre[1])
        return abs(d - s.radius) < ON_CIRCLE_XY and abs(x[2] - s.centre[2]) < v.params["NAV_MC_ALT_RAD"]

    def _unit_out(self) -> tuple[float, float, float]:
        """Unit vector centre -> vehicle (horizontal) and the horizontal distance."""
        v, s = self.p.v, self.s
        x = v.arrays.position(v.index)
        dn, de = x[0] - s.centre[0], x[1] - s.centre[1]
        d = math.hypot(dn, de)
        if d < 1e-3:
            return 1.0, 0.0, d
        return dn / d, de / d, d

    def _approach(self) -> None:
        """An AUTO trajectory to the nearest point of the circle, at the centre's altitude, facing the centre."""
        v, s = self.p.v, self.s
        un, ue, _ = self._unit_out()
        target = (s.centre[0] + s.radius * un, s.centre[1] + s.radius * ue, s.centre[2])
        s.phase = OrbitPhase.APPROACH
        v.arrays.ramp(v.index, v.arrays.position(v.index), target, v.params["MPC_XY_CRUISE"], math.atan2(-ue, -un))

    def tick(self, t: float) -> None:
        """10 Hz in orbit mode: approach until on the circle, then the circle's setpoint; the status message."""
        v, s = self.p.v, self.s
        on = self._on_circle()
        if s.phase is OrbitPhase.APPROACH and (on or not v.arrays.ramp_active[v.index]):
            s.phase = OrbitPhase.CIRCLE if on else s.phase
            if not on:
                self._approach()
        elif s.phase is OrbitPhase.CIRCLE and not on:
            self._approach()
        if s.phase is OrbitPhase.CIRCLE:
            self._circle()
        if t - s.last_status >= STATUS_PERIOD - 1e-6:
            s.last_status = t
            msg = self.status()
            for link in v.links:
                link.queue(msg)

    def _circle(self) -> None:
        """PX4's circle (FlightTaskOrbit): horizontally a velocity setpoint only (no position), the tangent at the
        orbit's speed plus a radial correction of 1 m/s per m of radius error, with the centripetal acceleration of
        the requested circle as feed-forward; the altitude held at the centre's.

        The horizontal loop is then the envelope's world-frame velocity PID alone: its integral cannot follow the
        drag of a circling vehicle (a disturbance that turns with it), so the vehicle flies slower than asked, and
        the feed-forward sized for the requested speed pulls it less inward than the radial correction pushes it out
        at that speed, so wider: as PX4 flies (10.75 m at 2.3 m/s for 10 m at 3 m/s, docs/fidelity.md)."""
        v, s = self.p.v, self.s
        un, ue, d = self._unit_out()
        r, vel = s.radius, s.velocity
        radial = r - d
        velocity = (-ue * vel + radial * un, un * vel + radial * ue, 0.0)
        acc = (-un * vel * vel / r, -ue * vel * vel / r, 0.0)
        yaw, rate = self._heading(un, ue)
        x = v.arrays.position(v.index)
        t = OffboardTarget(KIND_POSITION, (x[0], x[1], s.centre[2]), velocity, acc, (False, False, True), True, True,
                           yaw, rate)  # fmt: skip
        v.arrays.offboard(v.index, t, True)

    def _heading(self, un: float, ue: float) -> tuple[float | None, float | None]:
        s = self.s
        rate = s.velocity / s.radius
        if s.yaw is OrbitYaw.HOLD_INITIAL:
            return s.initial_heading, 0.0
        if s.yaw is OrbitYaw.FRONT_TANGENT:
            sign = 1.0 if s.velocity > 0 else -1.0
            return math.atan2(sign * un, -sign * ue), rate
        if s.yaw in (OrbitYaw.UNCONTROLLED, OrbitYaw.RC_CONTROLLED):
            return None, None
        return math.atan2(-ue, -un), rate  # FRONT_TO_CENTRE

    def status(self) -> mavlink.MAVLink_orbit_execution_status_message:
        """ORBIT_EXECUTION_STATUS as PX4: signed radius, MAV_FRAME_GLOBAL, centre lat/lon 1e7, altitude AMSL."""
        v, s = self.p.v, self.s
        f = v.local_frame
        lat, lon = offset_to_latlon(f.lat0, f.lon0, s.centre[0] + f.north0, s.centre[1] + f.east0)
        usec = int(max(0.0, v.clock() - v.boot_time) * 1e6)
        radius = math.copysign(s.radius, s.velocity)
        return mavlink.MAVLink_orbit_execution_status_message(
            usec, radius, mavlink.MAV_FRAME_GLOBAL, round(lat * 1e7), round(lon * 1e7), v.home_alt - s.centre[2])
