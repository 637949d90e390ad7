"""Moves of the ArduCopter personality's position reference (GUIDED targets, DO_REPOSITION, RTL legs, AUTO items,
braking), flown through the fleet's position-control envelope (apps/sitl/envelope.py) with ArduCopter's limits
(ardupilot_params.ENVELOPE_MAP: WPNAV_SPEED, WPNAV_ACCEL, WPNAV_SPEED_UP/_DN, ANGLE_MAX, LAND_SPEED).

A move is the envelope's jerk-limited AUTO trajectory to the target: horizontal cruise at WPNAV_SPEED (or the
DO_CHANGE_SPEED / DO_REPOSITION speed), acceleration WPNAV_ACCEL, climb and descent within WPNAV_SPEED_UP / _DN, tilt
within ANGLE_MAX. With FC_ENVELOPE 0 the reference ramps at that speed, unshaped, as for PX4.
"""

from __future__ import annotations

import math

from flycam_sitl.apps.sitl.personality.base import Personality
from flycam_sitl.core import setpoint as spm
from flycam_sitl.core.setpoint import Mode


class ArduMoves(Personality):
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
              start: tuple[float, float, float] | None = None) -> None:  # fmt: skip
        """Move the reference from start (default: where it is) to target: horizontally at xy_speed (default
        WPNAV_SPEED or the DO_CHANGE_SPEED override), a vertical move at the climb / descent speed."""
        a, b = self.v.arrays, self.v.index
        start = self._reference() if start is None else start
        cap_xy, up, dn = self._limits()
        d = [t - s for t, s in zip(target, start, strict=True)]
        if math.hypot(d[0], d[1]) < 1e-3:
            speed = dn if d[2] > 0 else up
        else:
            speed = xy_speed or cap_xy
            if not a.envelope.enabled[b] and abs(d[2]) > 1e-6:  # unshaped: keep the vertical part in its limits
                speed = min(speed, (dn if d[2] > 0 else up) * math.hypot(d[0], d[1]) / abs(d[2]))
        a.ramp(b, start, target, max(speed, 0.05), yaw)

    def _brake(self) -> None:
        """Decelerate to the stopping point (the envelope's, at WPNAV_ACCEL) and hold there."""
        a, b = self.v.arrays, self.v.index
        a.hold(b, None, float(a.yaw_ref[b]))
