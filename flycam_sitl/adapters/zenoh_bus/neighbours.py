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
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from flycam_sitl.adapters.zenoh_bus import codec, keys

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


class NeighbourTable:
    """Newest AgentState per neighbour id, with liveliness and staleness."""

    def __init__(
        self,
        own_id: int,
        stale_after_s: float = 0.5,
        max_lag_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.own_id = own_id
        self.stale_after_s = stale_after_s
        self.max_lag_s = max_lag_s
        self._clock = clock
        self._lock = threading.RLock()
        self._latest: dict[int, Received] = {}
        self._alive: dict[int, bool] = {}
        self.rejected = 0
        self.accepted = 0
        self._rl = RateLimitedLog(log)

    # -- zenoh callbacks (run on zenoh threads: keep them tiny) --------------------------------------------------
    def on_sample(self, sample: Any) -> None:
        self.offer(str(sample.key_expr), sample.payload.to_bytes())

    def on_liveliness(self, sample: Any) -> None:
        agent_id = keys.agent_id_from_key(str(sample.key_expr))
        if agent_id is None or agent_id == self.own_id:
            return
        alive = sample.kind == _put_kind()
        with self._lock:
            self._alive[agent_id] = alive
            if not alive:
                self._latest.pop(agent_id, None)
        log.info("neighbour %d %s", agent_id, "alive" if alive else "gone (liveliness withdrawn)")

    # -- plain API (also used by tests and in-process benchmarks) -------------------------------------------------
    def offer(self, key: str, payload: bytes) -> codec.AgentState | None:
        """Validate and store one sample; returns the stored state, or None (and logs) if it was rejected."""
        key_id = keys.agent_id_from_key(key)
        try:
            state = codec.decode_agent(payload)
        except codec.PayloadError as exc:
            self._reject(key, f"malformed payload on {key}: {exc}")
            return None
        if key_id is None or key_id != state.agent_id:
            self._reject(key, f"payload for agent {state.agent_id} arrived on key {key}")
            return None
        if state.agent_id == self.own_id:
            return None
        now = self._clock()
        with self._lock:
            if self._alive.get(state.agent_id) is False:
                self._reject(key, f"sample from agent {state.agent_id} after its liveliness was withdrawn")
                return None
            prev = self._latest.get(state.agent_id)
            if prev is not None and state.t < prev.state.t:
                self._reject(key, f"stale sample t={state.t:.3f} < {prev.state.t:.3f} on {key}")
                return None
            self._latest[state.agent_id] = Received(state, now)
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

    def last_states(self) -> dict[int, codec.AgentState]:
        """The newest state of every publisher heard (stale or not) whose liveliness was not withdrawn."""
        with self._lock:
            return {i: rec.state for i, rec in self._latest.items() if self._alive.get(i) is not False}

    def present_ids(self, now_sim: float | None = None) -> list[int]:
        return [s.agent_id for s in self.present(now_sim)]

    @contextmanager
    def attached(self, session: Any, fleet: str) -> Iterator[NeighbourTable]:
        """Subscribe this table to the fleet's agent states and liveliness tokens for the block's duration."""
        import zenoh

        live = session.liveliness().declare_subscriber(keys.agent_alive_all(fleet), self.on_liveliness, history=True)
        sub = session.declare_subscriber(keys.agent_state_all(fleet), self.on_sample, allowed_origin=zenoh.Locality.ANY)
        try:
            yield self
        finally:
            sub.undeclare()
            live.undeclare()


class TargetWatch:
    """Newest TargetState, with liveliness of the target process and staleness."""

    def __init__(self, stale_after_s: float = 0.5, clock: Callable[[], float] = time.monotonic) -> None:
        self.stale_after_s = stale_after_s
        self._clock = clock
        self._lock = threading.RLock()
        self._latest: tuple[codec.TargetState, float] | None = None
        self._alive: bool | None = None
        self.rejected = 0
        self._rl = RateLimitedLog(log)

    def on_sample(self, sample: Any) -> None:
        self.offer(str(sample.key_expr), sample.payload.to_bytes())

    def on_liveliness(self, sample: Any) -> None:
        alive = sample.kind == _put_kind()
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

    def latest(self) -> codec.TargetState | None:
        """The newest target state if it is fresh and the target is alive, else None."""
        with self._lock:
            latest, alive = self._latest, self._alive
        if latest is None or alive is False or self._clock() - latest[1] > self.stale_after_s:
            return None
        return latest[0]

    @contextmanager
    def attached(self, session: Any, fleet: str) -> Iterator[TargetWatch]:
        live = session.liveliness().declare_subscriber(keys.target_alive(fleet), self.on_liveliness, history=True)
        sub = session.declare_subscriber(keys.target_state(fleet), self.on_sample)
        try:
            yield self
        finally:
            sub.undeclare()
            live.undeclare()


def _put_kind() -> Any:
    import zenoh

    return zenoh.SampleKind.PUT
