"""PX4 flight-task messages: MAV_CMD_DO_ORBIT (34) and FOLLOW_TARGET (144, a target report from a ground station).

The decoding and range checks are here (adapters/mavlink/follow.py for FOLLOW_TARGET); what the vehicle does is the
personality's (PX4: px4/orbit.py, px4/follow.py). A malformed FOLLOW_TARGET is dropped with a rate-limited warning.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.follow import FollowTargetError, decode_follow_target
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router, Target


class TaskCapability(Capability):
    def register(self, router: Router) -> None:
        router.on_command(mavlink.MAV_CMD_DO_ORBIT, lambda c: self.v.personality.orbit_command(c))
        router.on_message(mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET, self._on_follow_target, Target.NONE)

    def _on_follow_target(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        try:
            fix = decode_follow_target(msg, self.v.local_frame)
        except FollowTargetError as e:
            self.v.warn(link_index, "follow_target", f"FOLLOW_TARGET refused: {e}")
            return
        self.v.personality.follow_target(fix)
