"""Moves of the ArduCopter personality's position reference (GUIDED targets, DO_REPOSITION, RTL legs, AUTO items,
braking), flown through the fleet's position-control envelope (apps/sitl/envelope.py) with ArduCopter's limits
(ardupilot_params.ENVELOPE_MAP: WPNAV_SPEED, WPNAV_ACCEL, WPNAV_SPEED_UP/_DN, ANGLE_MAX, LAND_SPEED).

GUIDED position targets and the take-off fly the position controller's command model (core/ap_shaper.py); RTL's
climb and return and AUTO's waypoint legs are AC_WPNav S-curve legs (core/scurve.py: WPNAV_SPEED or RTL_SPEED,
WPNAV_SPEED_UP/_DN, WPNAV_ACCEL, WPNAV_ACCEL_Z, WPNAV_JERK, the snap from ATC_INPUT_TC); holds fly the envelope's
jerk-limited trajectory. With FC_ENVELOPE 0 the reference ramps at the move's speed, unshaped, as for PX4.
"""

from __future__ import annotations

import math

import numpy as np

from flycam_sitl.adapters.mavlink.copter_modes import CopterMode
from flycam_sitl.adapters.mavlink.offboard import KIND_VELOCITY, OffboardTarget
from flycam_sitl.apps.sitl.envelope import WaypointLeg
from flycam_sitl.apps.sitl.personality.base import Personality
from flycam_sitl.core import setpoint as spm
from flycam_sitl.core.pos_arrays import EnvelopeMode
from flycam_sitl.core.scurve import Limits, wpnav_jerk_snap
from flycam_sitl.core.setpoint import Mode

LAND_Z = 0.5  # m below the ground: a descent's reference ends under the ground so the vehicle settles on it
BRAKE_DONE = 0.2  # m/s: below this horizontal speed a brake becomes a position hold where the vehicle is
#: ATC_INPUT_TC's default (s): the attitude controller's input time constant, which sets AC_WPNav's S-curve snap
ATC_INPUT_TC = 0.15


class ArduMoves(Personality):
    speed_xy: float | None = None  # DO_CHANGE_SPEED overrides (m/s) until the next mode change
    speed_up: float | None = None
    speed_dn: float | None = None
    braking = False  # a brake's zero-velocity target is running (``_brake_tick`` turns it into a hold)

    def _cms(self, name: str) -> float:
        return self.v.params[name] * 0.01

    def _limits(self) -> tuple[float, float, float]:
        p = self._cms
        return (self.speed_xy or p("WPNAV_SPEED"), self.speed_up or p("WPNAV_SPEED_UP"),
                self.speed_dn or p("WPNAV_SPEED_DN"))  # fmt: skip

    def _reference(self) -> tuple[float, float, float]:
        """Where the position reference is (the vehicle's position if none is held)."""
        a, b = self.v.arrays, self.v.index
        row = a.setpoint.data[b]
        if row[spm.MODE] == Mode.POSITION:
            x = row[spm.X_D]
            return (float(x[0]), float(x[1]), float(x[2]))
        return a.position(b)

    def _wp_leg(self, xy_speed: float | None, via: tuple[float, float, float] | None = None) -> WaypointLeg:
        """AC_WPNav's S-curve limits: xy_speed (default WPNAV_SPEED or the DO_CHANGE_SPEED override), WPNAV_SPEED_UP
        / _DN, WPNAV_ACCEL, WPNAV_ACCEL_Z, WPNAV_JERK and its snap; the legs' time scaler settles in WPNAV_ACCEL /
        WPNAV_JERK seconds. ``via``: a fast waypoint, the corner within WPNAV_RADIUS and the corner acceleration
        (WPNAV_ACCEL_C's default 0: twice WPNAV_ACCEL)."""
        cap_xy, up, dn = self._limits()
        accel, jerk_param = self._cms("WPNAV_ACCEL"), self.v.params["WPNAV_JERK"]
        jerk, snap = wpnav_jerk_snap(jerk_param, ATC_INPUT_TC)
        limits = Limits(speed_xy=xy_speed or cap_xy, speed_up=up, speed_dn=dn, accel_xy=accel,
                        accel_z=self._cms("WPNAV_ACCEL_Z"), jerk=float(jerk), snap=float(snap))  # fmt: skip
        return WaypointLeg(limits, accel / jerk_param, via, self._cms("WPNAV_RADIUS"), 2.0 * accel)

    def _move(self, target: tuple[float, float, float], xy_speed: float | None = None, yaw: float | None = None,
              start: tuple[float, float, float] | None = None, guided: bool = False, leg: bool = False,
              via: tuple[float, float, float] | None = None) -> None:  # fmt: skip
        """Move the reference from start (default: where it is) to target: horizontally at xy_speed (default
        WPNAV_SPEED or the DO_CHANGE_SPEED override), a vertical move at the climb / descent speed. ``guided``: a
        GUIDED position target or take-off, shaped by the position controller's command model (PSC_JERK_XY,
        PSC_JERK_Z); ``leg``: an AC_WPNav S-curve leg from start (RTL's climb and return, AUTO's waypoints),
        through the fast waypoint ``via`` if given; else the envelope's jerk-limited trajectory (holds)."""
        a, b = self.v.arrays, self.v.index
        self.braking = False
        start = self._reference() if start is None else start
        cap_xy, up, dn = self._limits()
        d = [t - s for t, s in zip(target, start, strict=True)]
        if math.hypot(d[0], d[1]) < 1e-3:
            speed = dn if d[2] > 0 else up
        else:
            speed = xy_speed or cap_xy
            if not a.envelope.enabled[b] and abs(d[2]) > 1e-6:  # unshaped: keep the vertical part in its limits
                speed = min(speed, (dn if d[2] > 0 else up) * math.hypot(d[0], d[1]) / abs(d[2]))
        jerk = (self.v.params["PSC_JERK_XY"], self.v.params["PSC_JERK_Z"]) if guided else (0.0, 0.0)
        a.ramp(b, start, target, max(speed, 0.05), yaw, jerk, self._wp_leg(xy_speed, via) if leg else None)

    def _ramp_z(self, start: tuple[float, float, float], target: tuple[float, float, float], speed: float) -> None:
        """A vertical move at ``speed`` shaped by the position controller (LAND's descent: a climb-rate target)."""
        jerk = (self.v.params["PSC_JERK_XY"], self.v.params["PSC_JERK_Z"])
        self.braking = False
        self.v.arrays.ramp(self.v.index, start, target, max(speed, 0.05), None, jerk)

    def _at_wp_destination(self) -> bool:
        """The vehicle is within WPNAV_RADIUS of the running move's target (AC_WPNav reached_wp_destination's
        second condition for a leg that stops there)."""
        a, b = self.v.arrays, self.v.index
        d = a.ramp_target[b] - np.asarray(a.position(b))
        return bool(math.sqrt(float(d @ d)) <= self._cms("WPNAV_RADIUS"))

    def _brake(self) -> None:
        """Decelerate (the envelope's velocity loop, tilt within ANGLE_MAX) and hold where the vehicle stops, at the
        current altitude, as ArduCopter's brake to its stopping point. Without the envelope: hold here at once."""
        a, b = self.v.arrays, self.v.index
        vel = a.state.data[b, 3:6]
        if not a.envelope.enabled[b] or math.hypot(float(vel[0]), float(vel[1])) < BRAKE_DONE or self.v.landed():
            self._hold_here()
            return
        x = a.position(b)
        stop = OffboardTarget(KIND_VELOCITY, position=(0.0, 0.0, x[2]), pos_used=(False, False, True),
                              has_velocity=True, yaw=float(a.yaw_ref[b]))  # fmt: skip
        a.offboard(b, stop, False)
        self.braking = True

    def _hold_here(self) -> None:
        a, b = self.v.arrays, self.v.index
        self.braking = False
        if self._throttle_descends():
            self._pilot_descend()
            return
        a.hold(b, a.position(b), float(a.yaw_ref[b]))

    def _throttle_descends(self) -> bool:
        """LOITER and ALT_HOLD read the throttle stick; without RC it is at its minimum (ArduPilot SITL's RC3 1000):
        the pilot's climb rate is -PILOT_SPEED_DN, so the vehicle descends and lands (measured)."""
        return self.v.armed and self.v.mode in (CopterMode.LOITER, CopterMode.ALT_HOLD) and not self.v.landed()

    def _pilot_descend(self) -> None:
        """Descend to the ground at PILOT_SPEED_DN (0: PILOT_SPEED_UP), holding the horizontal position."""
        a, b = self.v.arrays, self.v.index
        x = a.position(b)
        self._ramp_z(x, (x[0], x[1], LAND_Z), self._cms("PILOT_SPEED_DN") or self._cms("PILOT_SPEED_UP"))

    def _brake_tick(self) -> None:
        """10 Hz: a brake that has slowed below BRAKE_DONE holds there (a brake replaced by another row: forgotten)."""
        if not self.braking:
            return
        a, b = self.v.arrays, self.v.index
        if a.envelope.command.mode[b] != EnvelopeMode.OFFBOARD:
            self.braking = False
        elif math.hypot(float(a.state.data[b, 3]), float(a.state.data[b, 4])) < BRAKE_DONE:
            self._hold_here()
