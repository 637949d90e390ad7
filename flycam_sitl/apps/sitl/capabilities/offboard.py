"""Offboard setpoints (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, SET_ATTITUDE_TARGET): decoded and validated by
adapters/mavlink/offboard.py, remembered with their arrival time, applied at once when the personality says so
(PX4: OFFBOARD and armed; ArduCopter: GUIDED, armed and flying) and as it says (personality.apply_setpoint).

The fleet's batched inbound path (apps/sitl/inbound.py) validates many LOCAL_NED setpoints at once and calls
:meth:`OffboardCapability.take_batched` for each accepted one (the target itself is built only if asked for)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.offboard import (
    OffboardTarget,
    SetpointError,
    decode_attitude_target,
    decode_global_target,
    decode_position_target,
)
from flycam_sitl.adapters.mavlink.offboard_batch import PositionTargets
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle


class OffboardCapability(Capability):
    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.last_sim = -math.inf  # sim time of the last valid setpoint
        self.last_wall = -math.inf
        self._target: OffboardTarget | None = None
        self._batched: tuple[PositionTargets, int] | None = None  # a batched target not yet built

    @property
    def last_target(self) -> OffboardTarget | None:
        """The last valid target (None: none since the boot)."""
        if self._batched is not None:
            targets, row = self._batched
            self._target = targets.target(row)
            self._batched = None
        return self._target

    @last_target.setter
    def last_target(self, target: OffboardTarget | None) -> None:
        self._target = target
        self._batched = None

    def register(self, router: Router) -> None:
        router.on_message(mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, self._on_setpoint)
        router.on_message(mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT, self._on_setpoint)
        router.on_message(mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, self._on_setpoint)

    def _decode(self, msg: mavlink.MAVLink_message) -> OffboardTarget:
        v = self.v
        a, b = v.arrays, v.index
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            return decode_position_target(msg, lambda: (a.position(b), a.yaw(b)),
                                          force_set_ok=v.personality.force_set_ok)  # fmt: skip
        if mid == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
            return decode_global_target(msg, lambda: (a.position(b), a.yaw(b)), v.local_frame,
                                        force_set_ok=v.personality.force_set_ok)  # fmt: skip
        return decode_attitude_target(msg)

    def _on_setpoint(self, msg: mavlink.MAVLink_message, link_index: int) -> None:
        v = self.v
        try:
            target = self._decode(msg)
        except SetpointError as exc:
            v.counts["bad_setpoint"] += 1
            v.rlog(f"{v.sysid}:sp", f"vehicle {v.sysid}: setpoint refused: {exc}")
            return
        self.last_sim = v.clock()
        self.last_wall = time.monotonic()
        self.last_target = target
        if v.personality.accepts_setpoints():
            v.personality.apply_setpoint(target)

    def take_batched(self, targets: PositionTargets, row: int, wall: float) -> bool:
        """Row ``row`` of a batch of valid targets arrived (at wall time ``wall``): remembered as ``_on_setpoint``
        remembers one; True if the personality applies it now (the caller then writes it with the batch)."""
        v = self.v
        self.last_sim = v.clock()
        self.last_wall = wall
        self._batched = (targets, row)
        return v.personality.accepts_setpoints()

    def fresh(self) -> bool:
        """A valid setpoint arrived within the personality's timeout (PX4: COM_OF_LOSS_T), in sim time or in wall
        time (so speed-ups do not starve)."""
        timeout = self.v.personality.setpoint_timeout()
        return self.v.timer_elapsed(self.last_sim, self.last_wall) <= timeout
