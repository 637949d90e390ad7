"""The routing table of a vehicle: capabilities register the message ids and MAV_CMDs they handle.

A capability (commands, modes, params, mission, offboard, telemetry requests, FTP, timesync/ping) is a small class
with a ``register(router)`` method; it calls ``router.on_message(msg_id, handler, target)`` for each message and
``router.on_command(command, handler)`` for each MAV_CMD (COMMAND_LONG and COMMAND_INT both reach it, acknowledged by
``adapters.mavlink.commands.CommandDispatcher``). ``target`` says how the message's target_system/target_component
are filtered, so the filter is declared where the message is handled, not in a list kept beside the handlers.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle


class Target(enum.Enum):
    """How a message's target fields are checked before its handler runs."""

    NONE = "none"  # the message has no target fields (TIMESYNC)
    ANY = "any"  # target_system 0 (broadcast) or ours, target_component 0 or 1
    OWN = "own"  # target_system must be ours (0 refused), any target_component (SET_MODE, as PX4)


MessageHandler = Callable[[mavlink.MAVLink_message, int], None]  # (message, index of the link it came on)


@dataclass
class Route:
    handler: MessageHandler
    target: Target


@dataclass
class Router:
    """One table msg_id -> handler built from the capabilities' registrations."""

    sysid: int
    routes: dict[int, Route] = field(default_factory=dict)
    dispatcher: cmds.CommandDispatcher = field(default_factory=cmds.CommandDispatcher)
    #: counters shared with the vehicle; "ignored_target": messages dropped, addressed to another system/component
    counts: dict[str, int] = field(default_factory=lambda: {"ignored_target": 0})
    command_link: int = 0  # link index of the command being handled (its answers and stream intervals go there)

    def on_message(self, msg_id: int, handler: MessageHandler, target: Target = Target.ANY) -> None:
        if msg_id in self.routes:
            raise ValueError(f"message {msg_id} registered twice")
        self.routes[msg_id] = Route(handler, target)

    def on_command(self, command: int, handler: cmds.Handler) -> None:
        if command in self.dispatcher.handlers:
            raise ValueError(f"MAV_CMD {command} registered twice")
        self.dispatcher.register(command, handler)

    def _for_us(self, msg: mavlink.MAVLink_message, target: Target) -> bool:
        if target is Target.NONE:
            return True
        ts = msg.target_system
        if target is Target.OWN:
            return bool(ts == self.sysid)
        return (ts == 0 or ts == self.sysid) and msg.target_component in (0, 1)

    def route(self, msg: mavlink.MAVLink_message, link_index: int) -> bool:
        """Run the handler of ``msg`` (True), or drop it: not handled here or addressed to someone else (False)."""
        r = self.routes.get(msg.get_msgId())
        if r is None:
            return False
        if not self._for_us(msg, r.target):
            self.counts["ignored_target"] = self.counts.get("ignored_target", 0) + 1
            return False
        r.handler(msg, link_index)
        return True


class Capability:
    """Base of the capability handlers: holds the vehicle; subclasses register their messages and commands."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle

    def register(self, router: Router) -> None:
        raise NotImplementedError

    def tick(self, t: float) -> None:
        """The vehicle's 10 Hz timers (called only for capabilities that override it)."""
        return None
