"""Shaped moves of the ArduCopter personality's position reference (GUIDED targets, DO_REPOSITION, RTL legs,
braking), until the core position-control envelope carries ArduPilot's limits.

A move of distance d runs the reference on a trapezoidal profile: acceleration WPNAV_ACCEL (fed forward to the
controller), cruise speed min(WPNAV_SPEED, SHAPE * sqrt(WPNAV_ACCEL * d)) horizontally and at most WPNAV_SPEED_UP /
_DN vertically, braking to stop exactly on the target. A 10 m GUIDED step peaks at ~3.7 m/s, as ArduCopter's
jerk-limited S-curve does. The profile is re-planned at the vehicle's 10 Hz tick (``_shape``); the core propagates
the reference (position, velocity, acceleration) in between.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

from flycam_sitl.apps.sitl.personality.base import Personality
from flycam_sitl.core import setpoint as spm
from flycam_sitl.core.setpoint import Mode

SHAPE = 0.7  # fraction of the triangular-profile peak sqrt(a d) a jerk-limited move cruises at


@dataclasses.dataclass
class Profile:
    """A shaped move of the position reference along the unit vector ``u`` to ``target``."""

    target: tuple[float, float, float]
    u: tuple[float, float, float]
    vmax: float  # m/s cruise
    accel: float  # m/s^2
    last_t: float  # sim time of the last re-plan


def _dot(a: Iterable[float], u: tuple[float, float, float]) -> float:
    x = list(a)
    return float(x[0] * u[0] + x[1] * u[1] + x[2] * u[2])


class ArduMoves(Personality):
    profile: Profile | None = None
    speed_xy: float | None = None  # DO_CHANGE_SPEED overrides (m/s) until the next mode change
    speed_up: float | None = None
    speed_dn: float | None = None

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
