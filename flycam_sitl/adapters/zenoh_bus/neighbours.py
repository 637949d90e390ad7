"""Latest-sample tables fed by tiny zenoh callbacks: neighbour agents and the target.

A callback only decodes and stores (under a lock) the newest sample per publisher; the agent's control loop reads a
snapshot. A neighbour counts as present while
- its liveliness token has not been withdrawn (a DELETE arrives ~10 ms after a crash, ~0.75 s after a freeze with
  the 1 s lease of :mod:`session`), and
- its newest sample arrived less than ``stale_after_s`` of wall time ago (default 0.5 s: catches a frozen process
  before the lease does), and
- (if the reader passes its own simulation time) the sample's time lags it by at most ``max_lag_s``.
Malformed payloads, payloads whose id disagrees with the key, and samples older than the newest one of the same
publisher are counted, logged (rate-limited) and ignored.

Traffic (a vehicle whose agent is gone, published by a traffic bridge from its GCS link: docs/zenoh.md "Traffic")
arrives on the same cell subscriptions and follows the same staleness rules; it has no liveliness token, and a
vehicle's traffic counts only while its own agent is not present (the agent's state supersedes it).
:meth:`NeighbourTable.obstacles` is what the law's repulsion reads: the present agents and the traffic.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from flycam_sitl.adapters.zenoh_bus import cells, codec, keys
from flycam_sitl.adapters.zenoh_bus.cells import CellSubscriptions

log = logging.getLogger(__name__)


class RateLimitedLog:
    """Log a repeated warning at most once per ``period_s`` per topic, with the number suppressed."""

    def __init__(self, logger: logging.Logger, period_s: float = 1.0) -> None:
        self._log = logger
        self._period = period_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._lock = threading.Lock()

    def warning(self, topic: str, msg: str) -> None:
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(topic, -1e9) < self._period:
                self._suppressed[topic] = self._suppressed.get(topic, 0) + 1
                return
            n = self._suppressed.pop(topic, 0)
            self._last[topic] = now
        self._log.warning("%s%s", msg, f" (+{n} similar suppressed)" if n else "")


@dataclass(frozen=True)
class Received:
    state: codec.AgentState
    wall: float  # time.monotonic() at reception
    cell: keys.Cell | None = None  # the cell of the key it came on


@dataclass(frozen=True)
class ReceivedTraffic:
    state: codec.TrafficState
    wall: float
    cell: keys.Cell | None = None


class NeighbourTable:
    """Newest AgentState per neighbour id, with liveliness and staleness."""

    def __init__(
        self,
        own_id: int,
        stale_after_s: float = 0.5,
        max_lag_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        rejections: RateLimitedLog | None = None,
    ) -> None:
        """``rejections``: where rejected samples are logged (rate-limited per key); tables of one host share one,
        so a bad sample offered to all of them is logged once."""
        self.own_id = own_id
        self.stale_after_s = stale_after_s
        self.max_lag_s = max_lag_s
        self._clock = clock
        self._lock = threading.RLock()
        self._latest: dict[int, Received] = {}
        self._alive: dict[int, bool] = {}
        self._tokens: dict[int, set[keys.Cell]] = {}  # cells of each agent's live tokens
        self._gone: dict[int, set[keys.Cell]] = {}  # cells where each agent's token was withdrawn
        self._traffic: dict[int, ReceivedTraffic] = {}  # newest traffic state per camera id
        self._cells: CellSubscriptions | None = None
        self._rho = self._cell_m = 0.0
        self._followed: tuple[float, float, float] | None = None  # position of the last move of the subscriptions
        self.rejected = 0
        self.accepted = 0
        self.traffic_accepted = 0
        self._rl = rejections if rejections is not None else RateLimitedLog(log)

    # -- zenoh callbacks (run on zenoh threads: keep them tiny) --------------------------------------------------
    def on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        if keys.parse_traffic_key(key) is not None:
            self.offer_traffic(key, sample.payload.to_bytes())
        else:
            self.offer(key, sample.payload.to_bytes())

    def on_liveliness(self, sample: Any) -> None:
        parsed = keys.parse_agent_key(str(sample.key_expr))
        if parsed is not None and parsed[0] != self.own_id:
            self.token(parsed[0], parsed[1], sample.kind == put_kind())

    # -- plain API (also used by tests and in-process benchmarks) -------------------------------------------------
    def token(self, agent_id: int, cell: keys.Cell, alive: bool) -> None:
        """Agent ``agent_id``'s liveliness token in ``cell`` appeared (``alive``) or was withdrawn. An agent counts
        as alive while one of its tokens is; when its last one goes it is gone (a crash, or it flew out of the cells
        this table hears: either way no longer a neighbour) and its later samples from a cell whose token went are
        refused until a token is back there (a sample from another cell means it flew there: its token is on its
        way)."""
        with self._lock:
            held = self._tokens.setdefault(agent_id, set())
            gone = self._gone.setdefault(agent_id, set())
            if alive:
                held.add(cell)
                gone.discard(cell)
            else:
                held.discard(cell)
                gone.add(cell)
            was = self._alive.get(agent_id)
            latest = self._latest.get(agent_id)
            if not held and latest is not None and latest.cell not in gone:
                # its newest sample came from a cell whose token we have not heard yet: it moved there (a token's
                # declaration can arrive after the samples and after the old cell's withdrawal)
                self._alive.pop(agent_id, None)
                return
            self._alive[agent_id] = bool(held)
            if not held:
                self._latest.pop(agent_id, None)
        if was is not bool(held):
            log.info("neighbour %d %s", agent_id, "alive" if held else "gone (liveliness withdrawn or out of reach)")

    def forget_cell(self, cell: keys.Cell) -> None:
        """This table no longer hears ``cell``: agents known only by their token there become unknown (not dead:
        when a token of theirs is heard again they count at once)."""
        with self._lock:
            for agent_id, held in list(self._tokens.items()):
                if cell in held:
                    held.discard(cell)
                    if not held:
                        del self._tokens[agent_id]
                        self._gone.pop(agent_id, None)
                        self._alive.pop(agent_id, None)
                        self._latest.pop(agent_id, None)
            for agent_id, rec in list(self._traffic.items()):
                if rec.cell == cell:
                    del self._traffic[agent_id]

    def offer_traffic(self, key: str, payload: bytes) -> codec.TrafficState | None:
        """Validate and store one traffic sample; returns the stored state, or None (and logs) if it was rejected."""
        try:
            state = codec.decode_traffic(payload)
        except codec.PayloadError as exc:
            self._reject(key, f"malformed traffic payload on {key}: {exc}")
            return None
        return self.offer_traffic_decoded(key, keys.parse_traffic_key(key), state)

    def offer_traffic_decoded(self, key: str, parsed: tuple[int, keys.Cell] | None,
                              state: codec.TrafficState) -> codec.TrafficState | None:  # fmt: skip
        """:meth:`offer_traffic` of a payload already decoded. Its own vehicle as traffic (the bridge has not seen
        this agent's token yet) is ignored; a sample older than a fresh one of the same vehicle is refused."""
        if parsed is None or parsed[0] != state.agent_id:
            self._reject(key, f"traffic payload for vehicle {state.agent_id} arrived on key {key}")
            return None
        if state.agent_id == self.own_id:
            return None
        now = self._clock()
        with self._lock:
            prev = self._traffic.get(state.agent_id)
            if prev is not None and state.t < prev.state.t and now - prev.wall <= self.stale_after_s:
                self._reject(key, f"stale traffic sample t={state.t:.3f} < {prev.state.t:.3f} on {key}")
                return None
            self._traffic[state.agent_id] = ReceivedTraffic(state, now, parsed[1])
            self.traffic_accepted += 1
        return state

    def offer(self, key: str, payload: bytes) -> codec.AgentState | None:
        """Validate and store one sample; returns the stored state, or None (and logs) if it was rejected."""
        try:
            state = codec.decode_agent(payload)
        except codec.PayloadError as exc:
            self._reject(key, f"malformed payload on {key}: {exc}")
            return None
        return self.offer_decoded(key, keys.parse_agent_key(key), state)

    def offer_decoded(self, key: str, parsed: tuple[int, keys.Cell] | None,
                      state: codec.AgentState) -> codec.AgentState | None:  # fmt: skip
        """:meth:`offer` for a payload already decoded (``state``) on ``key`` (``parsed``: its id and cell): a
        multi-agent host decodes a sample once for all its agents' tables."""
        return self.offer_received(key, parsed, Received(state, self._clock(), None if parsed is None else parsed[1]))

    def offer_received(self, key: str, parsed: tuple[int, keys.Cell] | None, rec: Received) -> codec.AgentState | None:
        """:meth:`offer_decoded` of a sample already stamped with its reception (``rec``; its cell: the key's): a
        multi-agent host stamps a sample once for all its agents' tables (tables of one clock)."""
        state = rec.state
        key_id, key_cell = (None, None) if parsed is None else parsed
        if key_id is None or key_id != state.agent_id:
            self._reject(key, f"payload for agent {state.agent_id} arrived on key {key}")
            return None
        if state.agent_id == self.own_id:
            return None
        with self._lock:
            if self._alive.get(state.agent_id) is False:
                if key_cell in self._gone.get(state.agent_id, ()):
                    self._reject(key, f"sample from agent {state.agent_id} after its liveliness was withdrawn")
                    return None
                del self._alive[state.agent_id]  # alive in a new cell (its token there not heard yet)
            prev = self._latest.get(state.agent_id)
            if prev is not None and state.t < prev.state.t:
                self._reject(key, f"stale sample t={state.t:.3f} < {prev.state.t:.3f} on {key}")
                return None
            self._latest[state.agent_id] = rec
            self.accepted += 1
        return state

    def _reject(self, key: str, msg: str) -> None:
        with self._lock:
            self.rejected += 1
        self._rl.warning(key, msg)

    def present(self, now_sim: float | None = None) -> list[codec.AgentState]:
        """Neighbours that count now, sorted by id."""
        now = self._clock()
        out = []
        with self._lock:
            items = list(self._latest.items())
            alive = dict(self._alive)
        for agent_id, rec in sorted(items):
            if alive.get(agent_id) is False:
                continue
            if now - rec.wall > self.stale_after_s:
                continue
            if now_sim is not None and now_sim - rec.state.t > self.max_lag_s:
                continue
            out.append(rec.state)
        return out

    def traffic(self, now_sim: float | None = None) -> list[codec.TrafficState]:
        """Traffic that counts now (the staleness rules of :meth:`present`), sorted by id: vehicles whose agent is
        not present."""
        now = self._clock()
        with self._lock:
            items = sorted(self._traffic.items())
        if not items:
            return []
        agents = set(self.present_ids(now_sim))
        return [rec.state for agent_id, rec in items
                if agent_id not in agents and now - rec.wall <= self.stale_after_s
                and (now_sim is None or now_sim - rec.state.t <= self.max_lag_s)]  # fmt: skip

    def obstacles(self, now_sim: float | None = None) -> list[codec.AgentState | codec.TrafficState]:
        """What the repulsion avoids: the present neighbours and the traffic, sorted by id (one entry per vehicle)."""
        out: list[codec.AgentState | codec.TrafficState] = [*self.present(now_sim), *self.traffic(now_sim)]
        out.sort(key=lambda s: s.agent_id)
        return out

    def last_states(self) -> dict[int, codec.AgentState]:
        """The newest state of every publisher heard (stale or not) whose liveliness was not withdrawn."""
        with self._lock:
            return {i: rec.state for i, rec in self._latest.items() if self._alive.get(i) is not False}

    def present_ids(self, now_sim: float | None = None) -> list[int]:
        return [s.agent_id for s in self.present(now_sim)]

    @contextmanager
    def attached(self, session: Any, fleet: str, near: Sequence[float] | None = None, rho: float = 0.0,
                 cell_m: float | None = None) -> Iterator[NeighbourTable]:  # fmt: skip
        """Subscribe this table to agent states and liveliness tokens for the block's duration: of every cell
        (``near`` None: the target, the view, recorders), or of the cells within ``rho`` of ``near`` (an agent;
        cells of ``cell_m``, default rho), moved with :meth:`follow`."""
        if near is None:
            with cells.all_cells(session, fleet, self.on_sample, self.on_liveliness):
                yield self
            return
        self._cell_m = float(cell_m or rho)
        self._rho = float(rho)
        self._cells = cells.CellSubscriptions(session, fleet, self.on_sample, self.on_liveliness, self.forget_cell)
        self._followed = None
        try:
            self.follow(near)
            yield self
        finally:
            self._cells.close()
            self._cells = None

    def follow(self, x: Sequence[float]) -> None:
        """Move the subscriptions to the cells around ``x`` (own position); no-op when attached to every cell."""
        if self._cells is not None and cells.moved(self._followed, x):
            self._followed = (float(x[0]), float(x[1]), float(x[2]))
            self._cells.move_to(cells.wanted_cells(x, self._rho, self._cell_m, self._cells.cells))

    @property
    def heard_cells(self) -> frozenset[keys.Cell]:
        return frozenset() if self._cells is None else self._cells.cells


#: s a target sample may lag the reader's vehicle time and still count (TargetWatch.latest; as a neighbour's)
TARGET_MAX_LAG_S = 1.0


class TargetWatch:
    """Newest TargetState, with liveliness of the target process and staleness."""

    def __init__(self, stale_after_s: float = 0.5, clock: Callable[[], float] = time.monotonic,
                 max_lag_s: float = TARGET_MAX_LAG_S) -> None:  # fmt: skip
        self.stale_after_s = stale_after_s
        self.max_lag_s = max_lag_s
        self._clock = clock
        self._lock = threading.RLock()
        self._latest: tuple[codec.TargetState, float] | None = None
        self._alive: bool | None = None
        self.rejected = 0
        self._rl = RateLimitedLog(log)

    def on_sample(self, sample: Any) -> None:
        self.offer(str(sample.key_expr), sample.payload.to_bytes())

    def on_liveliness(self, sample: Any) -> None:
        alive = sample.kind == put_kind()
        with self._lock:
            self._alive = alive
        log.info("target %s", "alive" if alive else "gone (liveliness withdrawn)")

    def offer(self, key: str, payload: bytes) -> bool:
        try:
            state = codec.decode_target(payload)
        except codec.PayloadError as exc:
            with self._lock:
                self.rejected += 1
            self._rl.warning(key, f"malformed payload on {key}: {exc}")
            return False
        with self._lock:
            if self._latest is not None and state.t < self._latest[0].t:
                self.rejected += 1
                self._rl.warning(key, f"stale target sample t={state.t:.3f} < {self._latest[0].t:.3f}")
                return False
            self._latest = (state, self._clock())
        return True

    def latest(self, now_sim: float | None = None) -> codec.TargetState | None:
        """The newest target state if it is fresh and the target is alive, else None.

        Fresh: with ``now_sim`` (the reader's own vehicle time on the team clock, the clock the target's ``t`` is
        on) the sample's time lags it by at most ``max_lag_s`` (as a neighbour's, NeighbourTable): a simulation
        running slower than real time (fly at a real-time factor of 0.15 on a loaded machine) delivers the 50 Hz
        target seconds of wall time apart while only a law step of its time passes, and a starved target process
        may miss half a second of it (an agent extrapolates the sample to its own time). Without ``now_sim`` (a
        reader with no vehicle clock: the recorder, the view) it arrived less than ``stale_after_s`` of wall time
        ago."""
        with self._lock:
            latest, alive = self._latest, self._alive
        if latest is None or alive is False:
            return None
        if now_sim is None:
            return None if self._clock() - latest[1] > self.stale_after_s else latest[0]
        return None if now_sim - latest[0].t > self.max_lag_s else latest[0]

    @contextmanager
    def attached(self, session: Any, fleet: str) -> Iterator[TargetWatch]:
        live = session.liveliness().declare_subscriber(keys.target_alive(fleet), self.on_liveliness, history=True)
        sub = session.declare_subscriber(keys.target_state(fleet), self.on_sample)
        try:
            yield self
        finally:
            sub.undeclare()
            live.undeclare()


def put_kind() -> Any:
    import zenoh

    return zenoh.SampleKind.PUT
