"""COMMAND_LONG / COMMAND_INT: decoded, validated and acknowledged by the dispatcher the other capabilities
registered their MAV_CMDs with; a command may change mode or arming, so a HEARTBEAT follows at once if it did and
the autopilot does that (``Personality.heartbeat_on_change``; not PX4)."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.apps.sitl.capabilities.base import Capability, Router


class CommandCapability(Capability):
    def register(self, router: Router) -> None:
        self.router = router
        router.on_message(mavlink.MAVLINK_MSG_ID_COMMAND_LONG, self._on_command)
        router.on_message(mavlink.MAVLINK_MSG_ID_COMMAND_INT, self._on_command)

    def _on_command(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        self.router.command_link = link_index
        self.router.dispatcher.handle(msg, self.v.links[link_index].queue)
        self.v.announce()
