"""Which agents are on the bus: their liveliness tokens in every cell, without their states (a traffic bridge).

An agent holds one token per cell it publishes in (docs/zenoh.md, "Spatial cells"); it is on the bus while one of
them is. :class:`AgentTokens` subscribes to every agent token of a fleet (``history=True``: the ones already declared
come first) and nothing else, so it costs a sample per token change, not per state.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from flycam_sitl.adapters.zenoh_bus import keys


class AgentTokens:
    """Live agent tokens by agent id; ``alive(i)``: agent i holds a token somewhere."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cells: dict[int, set[keys.Cell]] = {}
        self.changed_wall: dict[int, float] = {}  # time.monotonic() of each agent's last coming or going
        self.attached_wall: float | None = None

    def token(self, agent_id: int, cell: keys.Cell, alive: bool) -> None:
        with self._lock:
            held = self._cells.setdefault(agent_id, set())
            was = bool(held)
            if alive:
                held.add(cell)
            else:
                held.discard(cell)
            if was != bool(held):
                self.changed_wall[agent_id] = time.monotonic()

    def on_liveliness(self, sample: Any) -> None:
        import zenoh

        parsed = keys.parse_agent_key(str(sample.key_expr))
        if parsed is not None:
            self.token(parsed[0], parsed[1], sample.kind == zenoh.SampleKind.PUT)

    def alive(self, agent_id: int) -> bool:
        with self._lock:
            return bool(self._cells.get(agent_id))

    def seen(self, agent_id: int) -> bool:
        """Agent i held a token at some time since this table was attached."""
        with self._lock:
            return agent_id in self._cells

    def alive_ids(self) -> set[int]:
        with self._lock:
            return {i for i, held in self._cells.items() if held}

    @contextmanager
    def attached(self, z: Any, fleet: str) -> Iterator[AgentTokens]:
        sub = z.liveliness().declare_subscriber(keys.agent_alive_all(fleet), self.on_liveliness, history=True)
        self.attached_wall = time.monotonic()
        try:
            yield self
        finally:
            sub.undeclare()
