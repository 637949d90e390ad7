"""Link services every autopilot answers: TIMESYNC, PING (broadcast pings are answered to their sender) and FTP
(no file system, but a prompt NAK so clients fall back at once: adapters/mavlink/ftp.py)."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import ftp, timesync
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router, Target


class ServiceCapability(Capability):
    def register(self, router: Router) -> None:
        router.on_message(mavlink.MAVLINK_MSG_ID_TIMESYNC, self._timesync, Target.NONE)
        router.on_message(mavlink.MAVLINK_MSG_ID_PING, self._ping)
        router.on_message(mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL, self._ftp)

    def _timesync(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        timesync.handle(msg, int(self.v.clock() * 1e9), self.v.links[link_index].queue)

    def _ping(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        if msg.target_system == 0:
            reply = mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
            self.v.links[link_index].queue(reply)

    def _ftp(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        ftp.handle(msg, self.v.links[link_index].queue)
