"""MANUAL_CONTROL (69): the sticks of a joystick or of MAVSDK's manual_control plugin, for the vehicle whose system
id is the message's target (others are dropped, as PX4 does). Decoded and validated by adapters/mavlink/manual.py;
what the sticks do is the personality's (PX4: POSCTL/ALTCTL, personality/px4/manual.py). A malformed message is
counted and logged (rate-limited) and changes nothing."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.manual import decode_sticks
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router, Target


class ManualControlCapability(Capability):
    def register(self, router: Router) -> None:
        router.on_message(mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL, self._on_manual, Target.NONE)

    def _on_manual(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        v = self.v
        if msg.target != v.sysid:
            v.counts["ignored_target"] += 1
            return
        try:
            sticks = decode_sticks(msg)
        except ValueError as exc:
            v.counts["bad_manual"] = v.counts.get("bad_manual", 0) + 1
            v.rlog(f"{v.sysid}:manual", f"vehicle {v.sysid}: MANUAL_CONTROL refused: {exc}")
            return
        v.personality.manual_control(sticks)
