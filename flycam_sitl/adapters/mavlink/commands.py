"""COMMAND_LONG / COMMAND_INT dispatch with COMMAND_ACK.

A vehicle registers one handler per MAV_CMD; a handler returns a MAV_RESULT and may return a follow-up to run after
the ACK went out (e.g. REQUEST_MESSAGE sends the message after acknowledging). Commands nobody handles are
acknowledged MAV_RESULT_UNSUPPORTED. A command with an infinite parameter is DENIED before any handler runs (NaN is
left to handlers: MAVLink uses it for "default"); handlers validate the rest (out of range -> DENIED).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

ACCEPTED: int = int(mavlink.MAV_RESULT_ACCEPTED)
TEMPORARILY_REJECTED: int = int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
DENIED: int = int(mavlink.MAV_RESULT_DENIED)
UNSUPPORTED: int = int(mavlink.MAV_RESULT_UNSUPPORTED)
FAILED: int = int(mavlink.MAV_RESULT_FAILED)
IN_PROGRESS: int = int(mavlink.MAV_RESULT_IN_PROGRESS)

FORCE_MAGIC = 21196.0  # COMPONENT_ARM_DISARM param2: arm/disarm regardless of checks


@dataclass(frozen=True)
class Command:
    """A command, whichever message carried it. For COMMAND_INT, x/y are degE7 and land in params[4:6] as degrees
    when the frame is global, or as-is (scaled 1e-4 m) when local, like PX4."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int
    is_int: bool = False
    frame: int = 0

    def param(self, i: int) -> float:
        """1-based parameter, as in the MAVLink spec."""
        return self.params[i - 1]

    def finite(self, *indices: int) -> bool:
        return all(math.isfinite(self.params[i - 1]) for i in indices)


Result = int | tuple[int, Callable[[], None] | None]
Handler = Callable[[Command], Result]

_GLOBAL_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}


def from_message(msg: mavlink.MAVLink_message) -> Command:
    if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
        x, y = int(msg.x), int(msg.y)
        if int(msg.frame) in _GLOBAL_FRAMES:
            px, py = x * 1e-7, y * 1e-7
        else:
            px, py = x * 1e-4, y * 1e-4
        # INT32_MAX in x/y means "unset", as NaN does for floats
        if x == 0x7FFFFFFF:
            px = math.nan
        if y == 0x7FFFFFFF:
            py = math.nan
        params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4), px, py, float(msg.z))
        return Command(int(msg.command), params, msg.get_srcSystem(), msg.get_srcComponent(), True, int(msg.frame))
    params = (
        float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
        float(msg.param5), float(msg.param6), float(msg.param7),
    )  # fmt: skip
    return Command(int(msg.command), params, msg.get_srcSystem(), msg.get_srcComponent())


class CommandDispatcher:
    def __init__(self) -> None:
        self.handlers: dict[int, Handler] = {}

    def register(self, command: int, handler: Handler) -> None:
        self.handlers[command] = handler

    def handle(self, msg: mavlink.MAVLink_message, send: Callable[[mavlink.MAVLink_message], None]) -> int:
        cmd = from_message(msg)
        handler = self.handlers.get(cmd.command)
        after: Callable[[], None] | None = None
        if handler is None:
            result = UNSUPPORTED
        elif any(math.isinf(v) for v in cmd.params):
            result = DENIED  # NaN may mean "default"; an infinite parameter is always malformed
        else:
            try:
                out = handler(cmd)
            except (ValueError, OverflowError, ArithmeticError):
                out = DENIED
            if isinstance(out, tuple):
                result, after = out
            else:
                result = out
        send(
            mavlink.MAVLink_command_ack_message(
                cmd.command & 0xFFFF, result, 0, 0, cmd.source_system & 0xFF, cmd.source_component & 0xFF
            )
        )
        if after is not None and result == ACCEPTED:
            after()
        return int(result)
