"""Flight commands (MAVSDK's action plugin, server side): arm/disarm, takeoff, land, RTL, goto.

Generic MAVLink checks live here (parameter ranges every autopilot shares); what the command does is the
personality's (PX4: NaN takeoff altitude = MIS_TAKEOFF_ALT, RTL legs, ...).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router


def _latlon_valid(lat: float, lon: float) -> bool:
    """NaN (unset) or in range."""
    return not ((math.isfinite(lat) and abs(lat) > 90) or (math.isfinite(lon) and abs(lon) > 180))


class ActionCapability(Capability):
    def register(self, router: Router) -> None:
        router.on_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, self._arm_disarm)
        router.on_command(mavlink.MAV_CMD_NAV_TAKEOFF, self._takeoff)
        router.on_command(mavlink.MAV_CMD_NAV_LAND, self._land)
        router.on_command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, self._rtl)
        router.on_command(mavlink.MAV_CMD_DO_REPOSITION, self._reposition)
        router.on_command(mavlink.MAV_CMD_DO_CHANGE_SPEED, lambda c: self.v.personality.change_speed(c))
        router.on_command(mavlink.MAV_CMD_CONDITION_YAW, lambda c: self.v.personality.condition_yaw(c))

    def _arm_disarm(self, c: cmds.Command) -> int:
        if not c.finite(1):
            return cmds.DENIED
        p = self.v.personality  # NaN (unused) is "not forced"
        if c.param(1) == 1.0:
            return self.v.arm(c.param(2) == p.force_arm_magic)
        if c.param(1) == 0.0:
            return self.v.disarm(c.param(2) == p.force_disarm_magic, "external command")
        return cmds.DENIED

    def _takeoff(self, c: cmds.Command) -> int:
        return self.v.personality.takeoff_command(c)

    def _land(self, c: cmds.Command) -> int:
        if not _latlon_valid(c.param(5), c.param(6)):
            return cmds.DENIED
        return self.v.personality.land()

    def _rtl(self, c: cmds.Command) -> int:
        return self.v.personality.return_to_launch()

    def _reposition(self, c: cmds.Command) -> int:
        lat, lon = c.param(5), c.param(6)
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
            return cmds.DENIED
        return self.v.personality.reposition(c)
