"""One zenoh subscription per cell fanned out to the neighbour tables of the agents hosted in one process.

A stand-alone agent attaches its own :class:`NeighbourTable` (to the cells around it) and :class:`TargetWatch` to its
own session. Agents hosted together share one session, and zenoh-python's per-sample receive path (~75-100 us of CPU
per sample and subscriber) is the cost that grows with the team: so the host declares ONE state subscriber and ONE
liveliness subscriber per cell that any of its agents needs (the union of their cells, :func:`cells.wanted_cells`)
and offers every sample of a cell only to the tables of the agents that need that cell (each table still validates,
drops its own id, tracks liveliness and staleness itself); one TargetWatch serves all hosted agents (read-only
snapshots). The host remembers the tokens of each cell, so an agent that starts needing a cell the host already
hears is told the agents there at once. Samples published by the hosted agents themselves are delivered locally by
the session (``Locality.ANY``), so hosted agents see each other like remote ones.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from flycam_sitl.adapters.zenoh_bus import codec, keys
from flycam_sitl.adapters.zenoh_bus.cells import CellSubscriptions, moved, wanted_cells
from flycam_sitl.adapters.zenoh_bus.keys import Cell
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, RateLimitedLog, Received, TargetWatch, put_kind

log = logging.getLogger("flycam_sitl.agent.host")


class SharedFeeds:
    """Neighbour tables of the hosted agents ``ids`` fed by one subscription per cell, plus one TargetWatch."""

    def __init__(self, ids: tuple[int, ...] | list[int], rho: float, cell_m: float | None = None,
                 stale_after_s: float = 0.5, max_lag_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        rejections = RateLimitedLog(logging.getLogger(NeighbourTable.__module__))  # one line per bad sample and host
        self.tables = {i: NeighbourTable(own_id=i, stale_after_s=stale_after_s, max_lag_s=max_lag_s, clock=clock,
                                         rejections=rejections) for i in ids}  # fmt: skip
        self.rho = float(rho)
        self.cell_m = float(cell_m or rho)
        self.watch = TargetWatch(clock=clock)
        self._clock = clock
        self.on_delivery: Callable[[int, codec.AgentState], None] | None = None  # (reader id, state): benchmarks
        self._lock = threading.Lock()  # the tables below (zenoh callbacks take it too)
        self._move_lock = threading.Lock()  # one move of the subscriptions at a time (callbacks never take it)
        self._wants: dict[int, set[Cell]] = {i: set() for i in ids}  # cells each hosted agent needs
        self._needed: dict[Cell, int] = {}  # the union of those: how many hosted agents need each cell
        self._readers: dict[Cell, tuple[NeighbourTable, ...]] = {}  # tables fed by each cell
        self._tokens: dict[Cell, set[int]] = {}  # live tokens heard per cell
        self._subs: CellSubscriptions | None = None
        self._followed: dict[int, tuple[float, float, float]] = {}  # position of each agent's last move
        self._mover: threading.Thread | None = None  # attached(mover=True): moves the subscriptions (follow)
        self._due: dict[int, tuple[float, float, float]] = {}  # moves for the mover: newest position per agent
        self._due_cv = threading.Condition()
        self._stopping = False

    def table(self, agent_id: int) -> NeighbourTable:
        return self.tables[agent_id]

    def on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        traffic = keys.parse_traffic_key(key)
        if traffic is not None:
            self._on_traffic(key, traffic, sample.payload.to_bytes())
            return
        parsed = keys.parse_agent_key(key)
        readers = self._readers.get(parsed[1], ()) if parsed is not None else tuple(self.tables.values())
        payload = sample.payload.to_bytes()
        try:
            decoded = codec.decode_agent(payload)  # once for all the readers, stamped once (the tables' one clock)
        except codec.PayloadError:
            decoded = None
        hook = self.on_delivery
        if decoded is None:
            for t in readers:  # garbage: each table rejects (and logs) it itself
                t.offer(key, payload)
            return
        rec = Received(decoded, self._clock(), None if parsed is None else parsed[1])
        for t in readers:
            state = t.offer_received(key, parsed, rec)
            if hook is not None and state is not None:
                hook(t.own_id, state)

    def _on_traffic(self, key: str, parsed: tuple[int, Cell], payload: bytes) -> None:
        """A traffic sample of a cell: decoded once, offered to the tables that hear that cell."""
        try:
            decoded = codec.decode_traffic(payload)
        except codec.PayloadError:
            decoded = None
        for t in self._readers.get(parsed[1], ()):
            if decoded is None:
                t.offer_traffic(key, payload)
            else:
                t.offer_traffic_decoded(key, parsed, decoded)

    def on_liveliness(self, sample: Any) -> None:
        parsed = keys.parse_agent_key(str(sample.key_expr))
        if parsed is None:
            return
        agent_id, cell = parsed
        alive = sample.kind == put_kind()
        with self._lock:
            held = self._tokens.setdefault(cell, set())
            if alive:
                held.add(agent_id)
            else:
                held.discard(agent_id)
            readers = self._readers.get(cell, ())
        for t in readers:
            if agent_id != t.own_id:
                t.token(agent_id, cell, alive)

    def follow(self, agent_id: int, x: Sequence[float]) -> None:
        """Agent ``agent_id`` is at ``x``: hear the cells it needs (and stop hearing those nobody needs); with a
        mover (``attached(..., mover=True)``) on the mover's thread: the caller never waits on zenoh's declares."""
        if not moved(self._followed.get(agent_id), x):
            return
        at = (float(x[0]), float(x[1]), float(x[2]))
        self._followed[agent_id] = at
        if self._mover is None:
            with self._move_lock:
                self._follow(agent_id, at)
            return
        with self._due_cv:
            self._due[agent_id] = at  # the newest position of each agent: older moves are superseded
            self._due_cv.notify()

    def _move_forever(self) -> None:
        """The mover's thread: the due moves, the newest position of each agent, one at a time."""
        while True:
            with self._due_cv:
                while not self._due and not self._stopping:
                    self._due_cv.wait()
                if self._stopping:
                    return
                due, self._due = self._due, {}
            for agent_id, at in due.items():
                try:
                    with self._move_lock:
                        self._follow(agent_id, at)
                except Exception:  # a failed declare must not end the mover (the next move retries)
                    log.exception("host: moving the subscriptions of agent %d failed", agent_id)

    def _follow(self, agent_id: int, x: Sequence[float]) -> None:
        with self._lock:
            old = self._wants[agent_id]
            new = wanted_cells(x, self.rho, self.cell_m, old)
            if new == old:
                return
            self._wants[agent_id] = new
            changed = self._count_cells(new - old, old - new)  # the union of the agents' cells changed
            union = frozenset(self._needed) if changed else None
            me = self.tables[agent_id]
            for c in new - old:
                self._readers[c] = (*self._readers.get(c, ()), me)
            gained = {c: tuple(self._tokens.get(c, ())) for c in new - old}
        if self._subs is not None and union is not None:
            self._subs.move_to(union)  # new cells first, then the old ones go (no gap)
        for c, ids in gained.items():  # tokens the host already heard in cells new to this agent
            for i in ids:
                if i != agent_id:
                    me.token(i, c, True)
        with self._lock:
            for c in old - new:
                rest = tuple(t for t in self._readers.get(c, ()) if t is not me)
                if rest:
                    self._readers[c] = rest
                else:
                    self._readers.pop(c, None)
                    self._tokens.pop(c, None)
        for c in old - new:
            me.forget_cell(c)

    def _count_cells(self, added: set[Cell], dropped: set[Cell]) -> bool:
        """Count the hosted agents needing each cell (the lock is held); True if a cell became or stopped being
        needed by any of them (the subscriptions must move: the union of every agent's cells, kept as counts
        instead of re-built from all of them on every move of one)."""
        changed = False
        for c in added:
            k = self._needed.get(c, 0)
            self._needed[c] = k + 1
            changed |= k == 0
        for c in dropped:
            k = self._needed[c] - 1
            if k:
                self._needed[c] = k
            else:
                del self._needed[c]
                changed = True
        return changed

    @contextmanager
    def attached(self, session: Any, fleet: str, mover: bool = False) -> Iterator[SharedFeeds]:
        """Subscribe (the cells of the hosted agents as they :meth:`follow`, and the target) for the block;
        ``mover``: move the subscriptions on a thread of their own (a host's I/O loop must not wait on them)."""
        self._subs = CellSubscriptions(session, fleet, self.on_sample, self.on_liveliness)
        with self._move_lock, self._lock:
            needed = frozenset(self._needed)
        if needed:  # agents that followed before the subscriptions existed
            self._subs.move_to(needed)
        if mover:
            self._stopping = False
            self._mover = threading.Thread(target=self._move_forever, name="cell-mover", daemon=True)
            self._mover.start()
        try:
            with self.watch.attached(session, fleet):
                yield self
        finally:
            if self._mover is not None:
                with self._due_cv:
                    self._stopping = True
                    self._due_cv.notify()
                self._mover.join(5.0)
                self._mover = None
            with self._move_lock:
                self._subs.close()
                self._subs = None
