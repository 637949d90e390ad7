"""PX4's geofence in the SITL: the uploaded fence (inclusion/exclusion polygons and circles) and the failsafe cylinder
around home (GF_MAX_HOR_DIST, GF_MAX_VER_DIST), enforced with GF_ACTION through PX4Failsafe.failsafe_action.

As PX4's navigator (geofence.cpp) and commander: the check runs at 10 Hz (the vehicle's timers; PX4 every 200 ms) on
the position (GF_PREDICT = 1: on PX4's predicted test point, GeofenceBreachAvoidance's jerk-limited stop from the
largest acceleration, core/geofence.py:predicted_points) and only while GF_ACTION is not None; a breach while armed
says why (critical STATUSTEXT "Maximum distance from home reached (GF_MAX_HOR_DIST)", "Maximum altitude above home
reached (GF_MAX_VER_DIST)", "Geofence violation" for an area) and takes the action once: Warning nothing more, Hold
/ Return / Land switch mode with the failsafe flag, Terminate stops the motors. The action fires again only after
the vehicle was back inside. Arming is refused while the vehicle is outside ("Preflight Fail: Vehicle outside
geofence"). An uploaded area that does not contain home (an exclusion area that does) or, in flight, the vehicle is
dropped with PX4's STATUSTEXT; the upload itself is acknowledged (as PX4). The batched geometry is core/geofence.py.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.fence import FENCE, Area, decode_areas, pack
from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.adapters.mavlink.params import INT32, REAL32, ParamSpec
from flycam_sitl.apps.sitl.personality.px4.failsafe import OffboardLossAction
from flycam_sitl.core.geofence import (
    BrakeLimits,
    FenceAreas,
    area_breached,
    braking_offsets,
    course_units,
    cylinder_breached,
    distance_to_fence,
    fence_breached,
    fence_margins,
    predicted_points,
)

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.personality.px4.auto import PX4Mission


class GeofenceAction(enum.IntEnum):
    """GF_ACTION values."""

    NONE = 0
    WARNING = 1
    HOLD = 2
    RETURN = 3
    TERMINATE = 4
    LAND = 5


#: the failsafe each GF_ACTION takes (None and Warning take none)
_FAILSAFE_OF = {
    GeofenceAction.HOLD: OffboardLossAction.HOLD,
    GeofenceAction.RETURN: OffboardLossAction.RETURN,
    GeofenceAction.TERMINATE: OffboardLossAction.TERMINATE,
    GeofenceAction.LAND: OffboardLossAction.LAND,
}

GEOFENCE_PARAMS = [
    ParamSpec("GF_ACTION", INT32, 2, 0, 5, "geofence breach action: 0 None, 1 Warning, 2 Hold, 3 Return, "
              "4 Terminate, 5 Land"),
    ParamSpec("GF_MAX_HOR_DIST", REAL32, 0.0, 0.0, 10000.0, "max horizontal distance from home (m), 0 = off"),
    ParamSpec("GF_MAX_VER_DIST", REAL32, 0.0, 0.0, 10000.0, "max height above home (m), 0 = off"),
    ParamSpec("GF_PREDICT", INT32, 0, 0, 1, "1: check the braking point instead of the position"),
]  # fmt: skip


@dataclass(frozen=True)
class Breach:
    """What one check found (each True = breached)."""

    horizontal: bool = False
    vertical: bool = False
    area: bool = False

    @property
    def any(self) -> bool:
        return self.horizontal or self.vertical or self.area


class GeofenceMonitor:
    """The geofence of one PX4 vehicle (owned by its personality)."""

    def __init__(self, personality: PX4Mission) -> None:
        self.p = personality
        self._areas = FenceAreas()
        self.breached = False  # latched at a breach while armed; cleared once back inside or disarmed
        self._idle: bool | None = None  # nothing to check (no area, no GF_MAX_*), until a GF_* or the fence changes
        personality.v.params.on_change.append(self._param_changed)

    @property
    def areas(self) -> FenceAreas:
        return self._areas

    @areas.setter
    def areas(self, areas: FenceAreas) -> None:
        self._areas = areas
        self._idle = None

    def _param_changed(self, name: str, value: float) -> None:
        if name.startswith("GF_"):
            self._idle = None

    def _nothing_to_check(self) -> bool:
        """No area and neither GF_MAX_HOR_DIST nor GF_MAX_VER_DIST set (the default): no array work in the tick."""
        idle = self._idle
        if idle is None:
            idle = self._idle = (self.areas.empty and self._param("GF_MAX_HOR_DIST", 0) <= 0
                                 and self._param("GF_MAX_VER_DIST", 0) <= 0)  # fmt: skip
        return idle

    def _param(self, name: str, default: float) -> float:
        params = self.p.v.params
        return params[name] if name in params else default

    def action(self) -> GeofenceAction:
        try:
            return GeofenceAction(int(self._param("GF_ACTION", 0)))
        except ValueError:
            return GeofenceAction.NONE

    # ------------------------------------------------------------ fence upload / clear
    def reload(self) -> None:
        """The stored fence changed: decode it, drop the areas PX4 would drop."""
        v = self.p.v
        items = v.mission.items.get(FENCE, [])
        frame = v.local_frame
        areas = decode_areas(items, lambda lat, lon: frame.to_local(lat, lon, frame.alt0)[:2])
        here = np.array([v.arrays.position(v.index)[:2]])
        check_here = self.action() is not GeofenceAction.NONE and not v.landed()
        kept: list[Area] = []
        for a in areas:
            if self._breaches(np.zeros((1, 2)), a):
                v.say(mavlink.MAV_SEVERITY_CRITICAL, "Geofence invalid, doesn't contain Home position")
            elif check_here and self._breaches(here, a):
                v.say(mavlink.MAV_SEVERITY_CRITICAL, "Geofence invalid, doesn't contain current vehicle position")
            else:
                kept.append(a)
        self.areas = pack(kept)
        self.breached = False

    @staticmethod
    def _breaches(points: NDArray[np.float64], area: Area) -> bool:
        poly, circle = area_breached(points, pack([area]))
        return bool(poly.any() or circle.any())

    def _limits(self) -> BrakeLimits:
        d = BrakeLimits()
        return BrakeLimits(self._param("MPC_ACC_HOR", d.acc_hor), self._param("MPC_ACC_HOR_MAX", d.acc_hor_max),
                           self._param("MPC_ACC_UP_MAX", d.acc_up), self._param("MPC_ACC_DOWN_MAX", d.acc_down),
                           self._param("MPC_JERK_AUTO", d.jerk))  # fmt: skip

    # ------------------------------------------------------------ checks
    def check(self) -> Breach:
        """Breaches of the test point (the position, or the braking point with GF_PREDICT) now."""
        v = self.p.v
        if self._nothing_to_check():
            return Breach()  # nothing to check (the default): no array work in the 10 Hz tick
        st = v.arrays.state
        b = v.index
        x = st.x[b : b + 1]
        if self._param("GF_PREDICT", 0) >= 1:
            x = predicted_points(x, st.v[b : b + 1], self._limits())
        hor, ver = cylinder_breached(x, self._param("GF_MAX_HOR_DIST", 0), self._param("GF_MAX_VER_DIST", 0))
        area = fence_breached(x[:, :2], self.areas) if not self.areas.empty else np.zeros(1, dtype=bool)
        return Breach(bool(hor[0]), bool(ver[0]), bool(area[0]))

    def tick(self) -> None:
        """10 Hz while armed: act once per breach."""
        if self._nothing_to_check():
            self.breached = False  # nothing to check (the default): what check() would find, without the action
            return
        action = self.action()
        if action is GeofenceAction.NONE:
            self.breached = False
            return
        found = self.check()
        if not found.any:
            self.breached = False
            return
        if self.breached:
            return
        self.breached = True
        self._report(found)
        failsafe = _FAILSAFE_OF.get(action)
        if failsafe is not None:
            self.p.leave_mission(FlightMode.HOLD)
            self.p.failsafe_action(failsafe, f"Failsafe activated: geofence breach, {action.name.lower()}")
            if action is GeofenceAction.HOLD and self.p.v.arrays.envelope.enabled[self.p.v.index]:
                self._hold_inside(found)

    def _hold_inside(self, found: Breach) -> None:
        """A geofence Hold loiters where PX4's GeofenceBreachAvoidance puts a multicopter (generateLoiterPoint/
        AltitudeForMulticopter), not at Hold's usual point: for an area, the braking point along the course unless
        the fence (bisected to 0.5 m along it) is nearer than that plus the fence margin, then the margin short of
        the fence; for GF_MAX_HOR_DIST, on the line from home through the test point at the limit less the margin;
        otherwise the braking point (above 0.5 m/s) or here. For GF_MAX_VER_DIST the altitude is the current one
        plus the signed vertical braking distance less the vertical margin (kept >= 1 m above home: a difference
        from PX4, which would accept a loiter point under ground)."""
        v = self.p.v
        a, b = v.arrays, v.index
        pos, vel = a.state.x[b : b + 1], a.state.v[b : b + 1]
        lim = self._limits()
        brake, brake_up = braking_offsets(vel, lim)
        margin, margin_up = fence_margins(lim)
        unit = course_units(vel)[0]
        here = pos[0, :2]
        if found.area:
            to_fence = float(distance_to_fence(pos[:, :2], unit[None, :], brake, self.areas)[0])
            ahead = to_fence - margin if brake[0] > to_fence - margin else float(brake[0])
            xy = here + unit * ahead
        elif found.horizontal:
            test = here + unit * brake[0]
            out = float(np.hypot(*test))
            toward = test / out if out > 1e-9 else unit
            xy = toward * max(self._param("GF_MAX_HOR_DIST", 0) - margin, 0.0)
        else:
            speed = float(np.hypot(vel[0, 0], vel[0, 1]))
            xy = here + unit * brake[0] if speed > 0.5 else here
        up = -float(pos[0, 2])
        if found.vertical:
            up = max(up + float(brake_up[0]) - margin_up, 1.0)
        a.hold(b, (float(xy[0]), float(xy[1]), -up))

    def _report(self, found: Breach) -> None:
        v = self.p.v
        crit = mavlink.MAV_SEVERITY_CRITICAL
        if found.horizontal:
            v.say(crit, f"Maximum distance from home reached ({self._param('GF_MAX_HOR_DIST', 0):.5f})")
        if found.vertical:
            v.say(crit, f"Maximum altitude above home reached ({self._param('GF_MAX_VER_DIST', 0):.5f})")
        if found.area:
            v.say(crit, "Geofence violation")

    def arming_refused(self) -> int | None:
        """PX4's preflight check: not armable outside the fence while GF_ACTION is not None."""
        if self.action() is GeofenceAction.NONE or not self.check().any:
            return None
        self.p.v.say(mavlink.MAV_SEVERITY_CRITICAL, "Preflight Fail: Vehicle outside geofence")
        return cmds.TEMPORARILY_REJECTED

    def disarmed(self) -> None:
        self.breached = False
