"""Mode changes: the SET_MODE message and MAV_CMD_DO_SET_MODE; the personality numbers the modes and rules on them.

SET_MODE must name this vehicle in target_system (0 is not accepted, as PX4 does); DO_SET_MODE follows the usual
command targeting.

PX4 (main of 2026-03) acknowledges DO_SET_MODE twice: its MAVLink receiver forwards the command to the commander
and, with no "don't ACK" for this command, answers ACCEPTED at once (whatever the mode); the commander then answers
with its own result (ACCEPTED, or DENIED for a mode it does not know). Real PX4 sends the two 2-8 ms apart (two
modules); here they leave in the same flush, receiver's first. PX4 later dropped the receiver's ACK (PX4-Autopilot
pull request 27343, May 2026): ``Personality.set_mode_receiver_ack``.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router, Target


class ModeCapability(Capability):
    def register(self, router: Router) -> None:
        self.router = router
        router.on_message(mavlink.MAVLINK_MSG_ID_SET_MODE, self._on_set_mode, Target.OWN)
        router.on_command(mavlink.MAV_CMD_DO_SET_MODE, self._do_set_mode)

    def _on_set_mode(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        p = self.v.personality
        mode = p.mode_from_set_mode(int(msg.base_mode), int(msg.custom_mode))
        result = cmds.FAILED if mode is None else self.v.set_mode(mode)
        if mode is not None:
            self.v.announce()
        if p.set_mode_acked:  # ArduCopter: COMMAND_ACK with command = the SET_MODE message id, on that link
            ack = mavlink.MAVLink_command_ack_message(mavlink.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, 0, 0)
            self.v.links[link_index].queue(ack)

    def _do_set_mode(self, c: cmds.Command) -> int:
        if self.v.personality.set_mode_receiver_ack:  # the receiver's ACK; the dispatcher sends the commander's
            ack = mavlink.MAVLink_command_ack_message(
                mavlink.MAV_CMD_DO_SET_MODE, cmds.ACCEPTED, 0, 0, c.source_system & 0xFF, c.source_component & 0xFF
            )
            self.v.links[self.router.command_link].queue(ack)
        mode = self.v.personality.mode_from_command(c)
        if mode is None:
            return cmds.DENIED
        return self.v.set_mode(mode)
