"""The agent's phases, exit codes, named waits and the take-off decision (pure: no I/O, unit-tested).

Every wait of the agent is a :class:`Wait`: what it waits for, a deadline in vehicle time, and an outcome when the
deadline passes (RETRY: log and wait again; GO_ON: log and enter the next phase; GIVE_UP: log, command Hold and exit
with a named :class:`ExitCode`). The table is in docs/agent.md ("Waits and timeouts").
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass

from flycam_sitl.adapters.mavlink.client.flavour import LandedState, ModeKind
from flycam_sitl.adapters.mavlink.client.link import Telemetry
from flycam_sitl.adapters.zenoh_bus.codec import FLAG_AIRBORNE, FLAG_OFFBOARD, FLAG_READY, AgentPhase, with_phase

log = logging.getLogger("flycam_sitl.agent")
Phase = AgentPhase  # the agent's phases are the ones it publishes (bits 8-11 of its state flags)

TAKEOFF_MIN_TOLERANCE_M = 1.5  # altitude fallback: within max(1.5 m, 30 %) of the take-off altitude
TAKEOFF_REL_TOLERANCE = 0.3
READY_LOG_S = 30.0  # READY: log what we wait for every this many vehicle s (outcome: keep waiting)
LINK_LOG_S = 10.0  # link lost: log again every this many wall s (outcome: keep listening)
AIRBORNE_M = 0.5  # above this relative altitude a vehicle counts as airborne (state flag, GO_ON of a take-off timeout)


class ExitCode(enum.IntEnum):
    """Exit status of an agent (and of ``flycam-sitl agent``; a multi-agent host exits with the largest)."""

    OK = 0  # stopped (signal, --duration done): the vehicle was handed to Hold
    ERROR = 1  # no vehicle / no HOME_POSITION within the connect timeout, or an unexpected failure
    USAGE = 2  # bad command line or mission file (cli)
    LEFT_OFFBOARD = 3  # the vehicle left OFFBOARD while flying the mission (pilot, failsafe): the agent stopped
    TAKEOFF_FAILED = 4  # arm/take-off refused until the deadline, or not airborne at the take-off deadline
    OFFBOARD_REFUSED = 5  # the autopilot did not enter OFFBOARD before the deadline (the agent commanded Hold)


class Outcome(enum.Enum):
    RETRY = "retry"
    GO_ON = "go on"
    GIVE_UP = "give up"


@dataclass
class Wait:
    """One named wait with a deadline in vehicle time."""

    what: str
    timeout_s: float
    outcome: Outcome
    exit_code: ExitCode = ExitCode.OK  # for GIVE_UP
    since: float = 0.0

    def start(self, t: float) -> Wait:
        self.since = t
        return self

    def expired(self, t: float) -> bool:
        return t - self.since >= self.timeout_s

    def message(self, agent_id: int, t: float, last: str, outcome: Outcome | None = None) -> str:
        """The log line of an expired wait: what, how long, the last values seen, and the outcome taken (default:
        the wait's own)."""
        out = self.outcome if outcome is None else outcome
        return (f"agent {agent_id}: waited {t - self.since:.1f} s (timeout {self.timeout_s:g} s) for {self.what}; "
                f"last seen: {last}; outcome: {out.value}"
                + (f" (exit {self.exit_code.name})" if out is Outcome.GIVE_UP else ""))  # fmt: skip


class TakeoffSignal(enum.Enum):
    """Why a take-off counts as complete (NONE: not yet)."""

    NONE = "none"
    AUTOPILOT_MODE = "mode left TAKEOFF for HOLD"
    LANDED_STATE = "landed state IN_AIR after TAKEOFF"
    ALTITUDE = "altitude within tolerance"


def takeoff_tolerance(altitude_m: float) -> float:
    return max(TAKEOFF_MIN_TOLERANCE_M, TAKEOFF_REL_TOLERANCE * altitude_m)


@dataclass
class TakeoffWatch:
    """Take-off completion from the autopilot's own signals first, then the altitude.

    - the mode was TAKEOFF (or the landed state TAKEOFF) and is now HOLD: the autopilot says it is done (PX4);
    - the autopilot's take-off was seen and EXTENDED_SYS_STATE now says IN_AIR outside the TAKEOFF mode;
    - while the mode or the landed state says TAKEOFF (ArduCopter has no take-off mode: its landed state is TAKEOFF
      during a GUIDED take-off, then IN_AIR), never complete;
    - fallback (no such signal, e.g. EXTENDED_SYS_STATE not streamed, or a missed TAKEOFF heartbeat): the mode is
      not TAKEOFF and the relative altitude is within :func:`takeoff_tolerance` of the target, with no
      condition on the vertical speed (a real SIH estimate wanders +-1 m at 0.1-0.6 m/s while hovering).
    """

    altitude_m: float
    seen_takeoff: bool = False
    announced: float | None = None  # the take-off altitude the autopilot announced (checked once)

    def update(self, mode: ModeKind, landed: LandedState, altitude: float) -> TakeoffSignal:
        if mode is ModeKind.TAKEOFF or landed is LandedState.TAKEOFF:
            self.seen_takeoff = True
        if mode is ModeKind.TAKEOFF or landed is LandedState.TAKEOFF:
            return TakeoffSignal.NONE  # the autopilot says it is still taking off (ArduCopter GUIDED: landed state)
        if self.seen_takeoff and mode is ModeKind.HOLD:
            return TakeoffSignal.AUTOPILOT_MODE
        if self.seen_takeoff and landed is LandedState.IN_AIR:
            return TakeoffSignal.LANDED_STATE
        if altitude >= self.altitude_m - takeoff_tolerance(self.altitude_m):
            return TakeoffSignal.ALTITUDE
        return TakeoffSignal.NONE


def state_flags(phase: Phase, tm: Telemetry) -> int:
    """The flags of the agent's published state: airborne, in OFFBOARD, READY, and the phase (bits 8-11)."""
    f = 0
    if tm.landed_state is LandedState.IN_AIR or -tm.x[2] > AIRBORNE_M:
        f |= FLAG_AIRBORNE
    if tm.mode is ModeKind.OFFBOARD:
        f |= FLAG_OFFBOARD
    if phase in (Phase.READY, Phase.FORMATION):
        f |= FLAG_READY
    return with_phase(f, phase)


ANNOUNCED_TOLERANCE_M = 0.15  # an announced take-off altitude this far from ours is logged (texts say 0.1 m)


def check_announced(agent_id: int, tm: Telemetry, altitude_m: float, watch: TakeoffWatch) -> bool | None:
    """Check, once, the take-off altitude the autopilot announced (``Telemetry.announced_takeoff_alt``: PX4's
    "Using default takeoff altitude: 2.5 m" when it took MIS_TAKEOFF_ALT, the SITL's "Takeoff to 7.0 m") against
    ours; a mismatch is logged (the hold after the take-off, at our altitude, climbs the rest). True: it agrees,
    False: it does not, None: nothing announced (yet)."""
    said = tm.announced_takeoff_alt
    if said is None or watch.announced is not None:
        return None
    watch.announced = said
    if abs(said - altitude_m) <= ANNOUNCED_TOLERANCE_M:
        log.info("agent %d: the autopilot announced a take-off to %.1f m, as asked", agent_id, said)
        return True
    log.warning("agent %d: the autopilot announced a take-off to %.1f m, not the %.2f m asked (a stale take-off "
                "parameter?); the hold after the take-off climbs the rest", agent_id, said, altitude_m)  # fmt: skip
    return False


@dataclass
class TickState:
    """What the tick loop carries from one tick to the next."""

    next_tick: float
    lost: Wait
    ready: Wait
    wait: Wait | None = None  # the current phase's wait (command, climb, offboard entry)
    takeoff: TakeoffWatch | None = None  # set once the take-off command was accepted
    retry_at: float = 0.0
    lost_logged: bool = False
    last_status: float = 0.0
    stream_since: float = 0.0  # vehicle time the OFFBOARD phase started streaming hold setpoints
    lost_since: float = 0.0  # wall time the vehicle link was found lost
    target_lost_since: float | None = None  # vehicle time the target was lost in FORMATION (until it is back)
    link_back_wall: float | None = None  # wall time the vehicle link came back after a loss (until a heartbeat)
    clock_moved_s: float = 0.0  # the vehicle clock's moved_s these times are on (client/clock.py)

    def move_times(self, dt: float) -> None:
        """The vehicle clock moved by ``dt`` (onto the team clock): every vehicle time kept here moves with it, so
        a wait keeps the time it has left and the tick grid its phase (wall times stay)."""
        self.next_tick += dt
        for w in (self.wait, self.ready):
            if w is not None:
                w.since += dt
        self.retry_at += dt
        self.stream_since += dt
        if self.target_lost_since is not None:
            self.target_lost_since += dt
        self.clock_moved_s += dt


def vehicle_values(tm: Telemetry) -> str:
    """The values a wait's log line shows."""
    return (f"alt={-tm.x[2]:.2f} m vz={tm.v[2]:+.2f} m/s landed={tm.landed_state.name} mode={tm.mode_name} "
            f"armed={tm.armed}")  # fmt: skip


def command_wait(timeout_s: float) -> Wait:
    return Wait("arm + take-off accepted", timeout_s, Outcome.GIVE_UP, ExitCode.TAKEOFF_FAILED)


def climb_wait(alt: float, timeout_s: float) -> Wait:
    return Wait(f"take-off to {alt:.1f} m (mode leaving TAKEOFF, or IN_AIR, or altitude within "
                f"{takeoff_tolerance(alt):.1f} m)", timeout_s, Outcome.GO_ON, ExitCode.TAKEOFF_FAILED)


def offboard_wait(timeout_s: float) -> Wait:
    return Wait("OFFBOARD in the heartbeat", timeout_s, Outcome.GIVE_UP, ExitCode.OFFBOARD_REFUSED)


def ready_wait() -> Wait:
    return Wait("the target to start", READY_LOG_S, Outcome.RETRY)


def lost_wait() -> Wait:
    return Wait("vehicle telemetry", LINK_LOG_S, Outcome.RETRY)
