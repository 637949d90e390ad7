"""The mission protocol (upload, download, clear) over a MissionStore; items are stored, not flown."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.mission import MissionStore
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

_MESSAGES = (
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST,
)  # fmt: skip


class MissionCapability(Capability):
    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.store = MissionStore()

    def register(self, router: Router) -> None:
        for mid in _MESSAGES:
            router.on_message(mid, self._on_message)
        # MISSION_ACK ends a download on the client side: nothing to do, but it is addressed (and filtered)
        router.on_message(mavlink.MAVLINK_MSG_ID_MISSION_ACK, self._ignore)

    def _on_message(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        self.store.handle(msg, self.v.links[link_index].queue)

    def _ignore(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        pass
