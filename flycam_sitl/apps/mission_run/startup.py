"""Which cameras hold up the start: what ``fly`` sees of every agent that is not READY yet.

The target starts only when every agent is READY (``target --wait-agents N``). While it waits, ``fly`` knows three
things per camera: the agent's own state on the bus (its liveliness and flags AIRBORNE / OFFBOARD / READY), the
vehicle's ground truth (altitude, vertical speed) and the agent's log (its last line about itself: phase, mode). A
:class:`Holdup` puts them in one line per camera; ``fly`` prints them once the start has waited
``HOLDUP_AFTER_S`` (and every ``HOLDUP_EVERY_S``), and in its error when the start-up timeout expires.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.zenoh_bus import codec

HOLDUP_AFTER_S = 15.0  # wall seconds of start-up after which fly names the cameras not READY
HOLDUP_EVERY_S = 10.0  # ... and names them again this often
#: the start-up timeout counts simulation time (over the speed); a fleet that hardly moves gets this many times it in
#: wall time before fly gives up (a real-time factor under 1 / STARTUP_WALL_FACTOR)
STARTUP_WALL_FACTOR = 10.0
#: wall s the SITL fleet's own start gets at least (a short --startup-timeout bounds the take-off, not the kernels'
#: loading); a longer --startup-timeout gives it that long
FLEET_START_MIN_S = 60.0


def fleet_start_timeout(startup_timeout_s: float) -> float:
    """Wall s the SITL fleet's start may take: the start-up timeout, at least FLEET_START_MIN_S."""
    return max(FLEET_START_MIN_S, startup_timeout_s)


def startup_over(wall_s: float, sim_s: float, timeout_s: float) -> bool:
    """The start-up timed out: ``timeout_s`` of ``sim_s`` (simulation seconds over the speed: wall seconds at a
    real-time factor of 1), or STARTUP_WALL_FACTOR times it of ``wall_s``."""
    return sim_s > timeout_s or wall_s > STARTUP_WALL_FACTOR * timeout_s


LOG_TAIL_BYTES = 65536  # how much of the end of an agent log is searched for its last line


class StartStatus(Enum):
    """How far one agent got towards READY, from its own published state."""

    SILENT = "no state on the bus (agent not connected to its vehicle, or not running)"
    GROUND = "on the ground"
    AIRBORNE = "airborne, not in OFFBOARD"
    OFFBOARD = "in OFFBOARD, not READY"
    READY = "READY"


def status_of(state: codec.AgentState | None) -> StartStatus:
    if state is None:
        return StartStatus.SILENT
    if state.flags & codec.FLAG_READY:
        return StartStatus.READY
    if state.flags & codec.FLAG_OFFBOARD:
        return StartStatus.OFFBOARD
    if state.flags & codec.FLAG_AIRBORNE:
        return StartStatus.AIRBORNE
    return StartStatus.GROUND


@dataclass(frozen=True)
class Holdup:
    """One camera that is not READY: its status, its vehicle's true altitude and climb rate, its last log line."""

    agent_id: int
    status: StartStatus
    altitude_m: float | None
    climb_mps: float | None
    last_log: str

    def describe(self) -> str:
        parts = [f"camera {self.agent_id}: {self.status.value}"]
        if self.altitude_m is not None and self.climb_mps is not None:
            alt, climb = round(self.altitude_m, 2) + 0.0, round(self.climb_mps, 2) + 0.0  # no "-0.00"
            parts.append(f"altitude {alt:.2f} m, climbing {climb:+.2f} m/s")
        if self.last_log:
            parts.append(f"last log: {self.last_log!r}")
        return ", ".join(parts)


def last_log_line(path: Path | None, agent_id: int) -> str:
    """The last line of an agent log about agent ``agent_id`` (from ``agent I:`` on), or ""."""
    if path is None:
        return ""
    try:
        with path.open("rb") as fh:
            fh.seek(max(0, fh.seek(0, 2) - LOG_TAIL_BYTES))
            text = fh.read().decode(errors="replace")
    except OSError:
        return ""
    tag = f"agent {agent_id}: "
    for line in reversed(text.splitlines()):
        at = line.find(tag)
        if at >= 0:
            return line[at + len(tag):].strip()
    return ""


def holdups(cameras: int, present: Sequence[codec.AgentState], x: NDArray[np.float64] | None,
            v: NDArray[np.float64] | None, logs: Mapping[int, Path]) -> list[Holdup]:  # fmt: skip
    """Every camera 0..cameras-1 that is not READY. ``present``: the agents alive on the bus; ``x``, ``v``: (N, 3)
    true NED positions and velocities of the vehicles (vehicle i flies camera i), or None; ``logs``: agent logs."""
    by_id = {s.agent_id: s for s in present}
    out = []
    for i in range(cameras):
        status = status_of(by_id.get(i))
        if status is StartStatus.READY:
            continue
        known = x is not None and v is not None and i < len(x)
        out.append(Holdup(i, status, float(-x[i, 2]) if known and x is not None else None,
                          float(-v[i, 2]) if known and v is not None else None,
                          last_log_line(logs.get(i), i)))  # fmt: skip
    return out


def describe(waiting: Sequence[Holdup]) -> str:
    """One line naming the cameras that hold up the start, and why."""
    if not waiting:
        return "every camera is READY (the target has not started yet)"
    ids = [h.agent_id for h in waiting]
    return f"start held up by camera(s) {ids}: " + "; ".join(h.describe() for h in waiting)
