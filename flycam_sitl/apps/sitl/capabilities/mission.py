"""Missions: the protocol (upload, download, clear) over a MissionStore, and flying them through the personality:
MAV_CMD_MISSION_START, MAV_CMD_DO_SET_MISSION_CURRENT and MISSION_SET_CURRENT; MISSION_CURRENT at 1 Hz and on every
change, MISSION_ITEM_REACHED when an item is reached (on every link, as PX4)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.mission import MISSION, MissionStore
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

CURRENT_PERIOD_S = 1.0  # MISSION_CURRENT stream (PX4: 1 Hz on the onboard link)

_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST,
)  # fmt: skip


class MissionCapability(Capability):
    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.store = MissionStore()
        self.store.on_change.append(lambda mtype: self.v.personality.mission_changed(mtype))
        self._next_current = 0.0

    def register(self, router: Router) -> None:
        for mid in _MESSAGES:
            router.on_message(mid, self._on_message)
        # MISSION_ACK ends a download on the client side: nothing to do, but it is addressed (and filtered)
        router.on_message(mavlink.MAVLINK_MSG_ID_MISSION_ACK, self._ignore)
        router.on_message(mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT, self._on_set_current)
        router.on_command(mavlink.MAV_CMD_MISSION_START, self._start)
        router.on_command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, self._set_current)

    def _on_message(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        self.store.handle(msg, self.v.links[link_index].queue)

    def _ignore(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        pass

    # ------------------------------------------------------------- flying
    def _start(self, c: cmds.Command) -> int:
        return self.v.personality.mission_start(c.param(1), c.param(2))

    def _set_current(self, c: cmds.Command) -> int:
        if not c.finite(1) or c.param(1) < 0:
            return cmds.DENIED
        return self.v.personality.set_mission_current(int(c.param(1)))

    def _on_set_current(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        self.v.personality.set_mission_current(int(msg.seq))
        self.send_current()

    # ------------------------------------------------------------- progress messages
    def current_message(self) -> mavlink.MAVLink_mission_current_message:
        seq, state = self.v.personality.mission_status()
        in_mode = 1 if getattr(self.v.mode, "name", "") in ("MISSION", "AUTO") else 0  # PX4 / ArduCopter
        return mavlink.MAVLink_mission_current_message(seq, self.store.count(MISSION), state, in_mode)

    def send_current(self) -> None:
        msg = self.current_message()
        for link in self.v.links:
            link.queue(msg)

    def send_reached(self, seq: int) -> None:
        msg = mavlink.MAVLink_mission_item_reached_message(seq)
        for link in self.v.links:
            link.queue(msg)

    def tick(self, t: float) -> None:
        """From the vehicle's 10 Hz timers: MISSION_CURRENT once a second, where the autopilot sends it unasked."""
        if not self.v.personality.mission_current_unasked:
            return
        if t >= self._next_current or not math.isfinite(self._next_current):
            self._next_current = t + CURRENT_PERIOD_S
            self.send_current()
