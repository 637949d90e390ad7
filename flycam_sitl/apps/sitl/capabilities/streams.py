"""Telemetry requests: MAV_CMD_REQUEST_MESSAGE, GET_HOME_POSITION, REQUEST_AUTOPILOT_CAPABILITIES,
SET_/GET_MESSAGE_INTERVAL.

Answers and interval changes apply to the link the command came on (each link has its own stream rates).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.telemetry import BUILDERS, STREAM_INDEX
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router


class StreamCapability(Capability):
    def register(self, router: Router) -> None:
        self.router = router
        router.on_command(mavlink.MAV_CMD_REQUEST_MESSAGE, self._request_message)
        router.on_command(mavlink.MAV_CMD_GET_HOME_POSITION, self._get_home)
        router.on_command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._capabilities)
        router.on_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, self._set_interval)
        router.on_command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, self._get_interval)

    def _send_version(self) -> cmds.Result:
        link = self.v.links[self.router.command_link]
        return cmds.ACCEPTED, lambda: link.queue(self.v.personality.autopilot_version())

    def _request_message(self, c: cmds.Command) -> cmds.Result:
        if not c.finite(1):
            return cmds.DENIED
        mid = int(c.param(1))
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._send_version()
        return self._send_once(mid)

    def _get_home(self, c: cmds.Command) -> cmds.Result:
        """MAV_CMD_GET_HOME_POSITION (410, MAVProxy's and older clients' request): as REQUEST_MESSAGE(242)."""
        return self._send_once(mavlink.MAVLINK_MSG_ID_HOME_POSITION)

    def _send_once(self, mid: int) -> cmds.Result:
        v = self.v
        s = STREAM_INDEX.get(mid)
        fn = v.snapshot_fn
        if s is None or fn is None:
            return cmds.DENIED
        if not v.personality.message_ready(mid):
            return cmds.ACCEPTED  # ArduPilot before its home is set: acknowledged, nothing sent
        link = v.links[self.router.command_link]
        return cmds.ACCEPTED, lambda: link.queue(BUILDERS[s](fn(), v.index, v))

    def _capabilities(self, c: cmds.Command) -> cmds.Result:
        if not c.finite(1) or c.param(1) != 1.0:
            return cmds.DENIED
        return self._send_version()

    def _set_interval(self, c: cmds.Command) -> int:
        if not c.finite(1, 2):
            return cmds.DENIED
        mid, us = int(c.param(1)), c.param(2)
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT and us != 0:
            return cmds.DENIED  # the heartbeat stays at 1 Hz: clients time out without it
        v = self.v
        if mid not in STREAM_INDEX:
            return cmds.FAILED  # PX4: an id it has no stream for
        ok = v.streams.set_interval(v.index, self.router.command_link, mid, us, v.clock())
        return cmds.ACCEPTED if ok else cmds.DENIED

    def _get_interval(self, c: cmds.Command) -> cmds.Result:
        if not c.finite(1):
            return cmds.DENIED
        mid = int(c.param(1))
        if mid not in STREAM_INDEX:
            return cmds.DENIED
        li = self.router.command_link
        us = self.v.streams.interval_us(self.v.index, li, mid)
        link = self.v.links[li]
        return cmds.ACCEPTED, lambda: link.queue(mavlink.MAVLink_message_interval_message(mid, us))
