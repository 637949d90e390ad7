"""The clients' HEARTBEATs on each link. PX4 sends STATUSTEXT only on links where a ground station (MAV_TYPE_GCS)
is heard; an ONBOARD_CONTROLLER or a silent client gets none (real PX4 sends it EVENT messages instead)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.apps.sitl.capabilities.base import Capability, Router, Target

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

GCS_TIMEOUT_S = 3.0  # wall s without a GCS HEARTBEAT before the link counts as without a ground station


class PeerCapability(Capability):
    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.gcs_seen = [-math.inf] * max(1, len(vehicle.links))  # wall time of the last GCS HEARTBEAT per link

    def register(self, router: Router) -> None:
        router.on_message(mavlink.MAVLINK_MSG_ID_HEARTBEAT, self._on_heartbeat, Target.NONE)

    def _on_heartbeat(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS and 0 <= link_index < len(self.gcs_seen):
            self.gcs_seen[link_index] = time.monotonic()

    def has_gcs(self, link_index: int) -> bool:
        """A MAV_TYPE_GCS HEARTBEAT arrived on this link within GCS_TIMEOUT_S."""
        seen = self.gcs_seen[link_index] if 0 <= link_index < len(self.gcs_seen) else -math.inf
        return time.monotonic() - seen <= GCS_TIMEOUT_S
