"""What an agent's tick loop carries between ticks, whichever thread runs the ticks.

A stand-alone agent ticks on its own thread, blocking on its own MAVLink socket. A hosted agent does the same while it
starts (CONNECT, TAKEOFF, OFFBOARD: the commands there wait for their acknowledgements) and hands its :class:`TickRun`
to the host's one I/O loop (:mod:`host_loop`) for the steady phases (READY, FORMATION), which never wait on the
vehicle; the loop hands it back for anything that may wait (a reboot's re-start, the offboard entry after a link loss,
the Hold at the end). Either way the same :meth:`Agent.tick` runs on the same state: the phase logic is one.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING

from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.zenoh_bus.cells import CellPublisher
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.apps.agent.phases import ExitCode, Phase, TickState

if TYPE_CHECKING:
    from flycam_sitl.apps.agent.agent import Agent

#: the phases a host's I/O loop ticks (nothing in them waits on the vehicle)
STEADY = (Phase.READY, Phase.FORMATION)


class Handback(enum.Enum):
    """Why the host's I/O loop gave an agent back to its own thread."""

    NONE = "none"  # still served by the loop (or never was)
    PHASE = "phase"  # left READY/FORMATION (offboard entry after a link loss), stopped, or exit code set
    REBOOTED = "rebooted"  # the vehicle rebooted: the thread re-runs the start-up (asks for streams: waits)
    FAILED = "failed"  # the tick raised (``TickRun.error``): the thread re-raises it
    CLOSED = "closed"  # the loop closed (host stopping)


@dataclass
class TickRun:
    """One agent's tick loop: its vehicle link, neighbour table, target watch, publisher, law period and state."""

    link: VehicleLink
    table: NeighbourTable
    watch: TargetWatch
    pub: CellPublisher
    dk: float
    st: TickState
    code: ExitCode | None = None  # set when a step ends the loop
    handback: Handback = Handback.NONE
    error: BaseException | None = None


def steady(agent: Agent, run: TickRun) -> bool:
    """Whether ``agent``'s next ticks may run on a host's I/O loop (READY/FORMATION, nothing pending that waits)."""
    return (agent.phase in STEADY and not agent.stop and not agent.grounded and run.code is None
            and run.link.fileno() is not None)  # fmt: skip
