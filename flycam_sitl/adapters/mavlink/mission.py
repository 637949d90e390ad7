"""Mission protocol (mission, fence, rally): list, upload, download, clear; decoded mission items for the autopilot
that flies them (apps/sitl/personality/px4/mission.py).

MISSION_REQUEST_LIST -> MISSION_COUNT (0 when empty, same mission_type). Upload: MISSION_COUNT ->
MISSION_REQUEST_INT(seq) for every item -> MISSION_ACK. MISSION_CLEAR_ALL -> MISSION_ACK ACCEPTED. Every completed
upload or clear calls ``on_change(mission_type)`` (a mission uploaded while flying replaces the old one). Fence
items are checked as they come and once complete (adapters/mavlink/fence.py): a bad one ends the upload with a
MISSION_ACK error, and the stored fence stays as it was.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeAlias

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import fence

MAX_ITEMS = 500
MISSION = mavlink.MAV_MISSION_TYPE_MISSION

Send = Callable[[mavlink.MAVLink_message], None]
Item: TypeAlias = mavlink.MAVLink_mission_item_int_message
#: per mission type: (check of one item, check of the complete upload), each a MAV_MISSION_RESULT
CHECKS: dict[int, tuple[Callable[[Item], int], Callable[[list[Item]], int]]] = {
    fence.FENCE: (fence.check_item, fence.check_fence),
}

#: frames whose altitude is relative to home (terrain frames are read as relative: no terrain here)
_RELATIVE_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})  # fmt: skip


@dataclass(frozen=True)
class MissionItem:
    """One stored mission item, decoded: position in degrees (None when lat/lon are both 0 = "here")."""

    seq: int
    command: int
    params: tuple[float, float, float, float]
    lat: float | None
    lon: float | None
    alt: float  # m, as given (see alt_relative)
    alt_relative: bool  # True: above home; False: AMSL

    def param(self, i: int) -> float:
        return self.params[i - 1]


def decode_item(it: mavlink.MAVLink_mission_item_int_message) -> MissionItem:
    here = int(it.x) == 0 and int(it.y) == 0
    return MissionItem(
        int(it.seq), int(it.command), (float(it.param1), float(it.param2), float(it.param3), float(it.param4)),
        None if here else int(it.x) * 1e-7, None if here else int(it.y) * 1e-7, float(it.z),
        int(it.frame) in _RELATIVE_FRAMES,
    )  # fmt: skip


class MissionStore:
    def __init__(self) -> None:
        self.items: dict[int, list[mavlink.MAVLink_mission_item_int_message]] = {}
        self._upload: dict[int, tuple[int, list[mavlink.MAVLink_mission_item_int_message]]] = {}
        self.on_change: list[Callable[[int], None]] = []

    def mission(self) -> list[MissionItem]:
        """The stored mission (type MISSION), decoded."""
        return [decode_item(it) for it in self.items.get(MISSION, [])]

    def start_index(self) -> int:
        """The item an uploaded mission starts at: the one flagged ``current``, else 0."""
        return next((i for i, it in enumerate(self.items.get(MISSION, [])) if int(it.current) == 1), 0)

    def _changed(self, mtype: int) -> None:
        for cb in self.on_change:
            cb(mtype)

    def count(self, mission_type: int = 0) -> int:
        return len(self.items.get(mission_type, []))

    def handle(self, msg: mavlink.MAVLink_message, send: Send) -> None:
        mid = msg.get_msgId()
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if mtype not in (0, 1, 2):
            send(mavlink.MAVLink_mission_ack_message(src_sys, src_comp, mavlink.MAV_MISSION_UNSUPPORTED, mtype))
            return
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
            send(mavlink.MAVLink_mission_count_message(src_sys, src_comp, self.count(mtype), mtype))
        elif mid == mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL:
            self.items.pop(mtype, None)
            self._upload.pop(mtype, None)
            send(mavlink.MAVLink_mission_ack_message(src_sys, src_comp, mavlink.MAV_MISSION_ACCEPTED, mtype))
            self._changed(mtype)
        elif mid == mavlink.MAVLINK_MSG_ID_MISSION_COUNT:
            n = int(msg.count)
            if n > MAX_ITEMS:
                send(mavlink.MAVLink_mission_ack_message(src_sys, src_comp, mavlink.MAV_MISSION_NO_SPACE, mtype))
                return
            if n == 0:
                self.items.pop(mtype, None)
                send(mavlink.MAVLink_mission_ack_message(src_sys, src_comp, mavlink.MAV_MISSION_ACCEPTED, mtype))
                self._changed(mtype)
                return
            self._upload[mtype] = (n, [])
            send(mavlink.MAVLink_mission_request_int_message(src_sys, src_comp, 0, mtype))
        elif mid in (mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM):
            self._on_item(msg, send, mtype)
        elif mid in (mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST):
            items = self.items.get(mtype, [])
            seq = int(msg.seq)
            if 0 <= seq < len(items):
                it = items[seq]
                send(
                    mavlink.MAVLink_mission_item_int_message(
                        src_sys, src_comp, seq, it.frame, it.command, it.current, it.autocontinue,
                        it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype,
                    )
                )  # fmt: skip
            else:
                bad = mavlink.MAV_MISSION_INVALID_SEQUENCE
                send(mavlink.MAVLink_mission_ack_message(src_sys, src_comp, bad, mtype))

    def _on_item(self, msg: mavlink.MAVLink_message, send: Send, mtype: int) -> None:
        """One uploaded item: stored if it is the next one; the last one completes the upload."""
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        up = self._upload.get(mtype)
        if up is None:
            return
        n, got = up
        seq = int(msg.seq)
        if seq != len(got):
            send(mavlink.MAVLink_mission_request_int_message(src_sys, src_comp, len(got), mtype))
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.z))
        if not all(math.isfinite(float(p)) or math.isnan(float(p)) for p in params):
            send(mavlink.MAVLink_mission_ack_message(src_sys, src_comp, mavlink.MAV_MISSION_INVALID, mtype))
            self._upload.pop(mtype, None)
            return
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_ITEM:
            msg = mavlink.MAVLink_mission_item_int_message(
                msg.target_system, msg.target_component, seq, msg.frame, msg.command, msg.current,
                msg.autocontinue, msg.param1, msg.param2, msg.param3, msg.param4,
                _deg_e7(msg.x), _deg_e7(msg.y), msg.z, mtype,
            )  # fmt: skip
        check_item, check_all = CHECKS.get(mtype, (_accept, _accept))
        result = check_item(msg)
        if result == mavlink.MAV_MISSION_ACCEPTED:
            got.append(msg)
            if len(got) < n:
                send(mavlink.MAVLink_mission_request_int_message(src_sys, src_comp, len(got), mtype))
                return
            result = check_all(got)
        del self._upload[mtype]
        send(mavlink.MAVLink_mission_ack_message(src_sys, src_comp, result, mtype))
        if result == mavlink.MAV_MISSION_ACCEPTED:
            self.items[mtype] = got
            self._changed(mtype)


def _accept(_: object) -> int:
    return int(mavlink.MAV_MISSION_ACCEPTED)


def _deg_e7(v: float) -> int:
    f = float(v)
    if not math.isfinite(f):
        return 0
    return max(-0x7FFFFFFF, min(0x7FFFFFFF, int(round(f * 1e7))))
