"""MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: param1 = 1 reboots the autopilot (the only way out of a crash).

PX4 refuses it while armed. The vehicle goes silent for REBOOT_GAP_S (no HEARTBEAT, no telemetry, no answers),
then comes back on the ground at its spawn point, disarmed, in its initial mode, with its parameters kept and its
boot time restarted (Vehicle.reboot / finish_reboot).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router

REBOOT_AUTOPILOT = 1.0


class SystemCapability(Capability):
    def register(self, router: Router) -> None:
        router.on_command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, self._reboot)

    def _reboot(self, c: cmds.Command) -> int:
        if not c.finite(1) or c.param(1) != REBOOT_AUTOPILOT:
            return cmds.UNSUPPORTED  # shutdown and the other components: not simulated
        if self.v.armed:
            return cmds.DENIED
        self.v.reboot()
        return cmds.ACCEPTED
