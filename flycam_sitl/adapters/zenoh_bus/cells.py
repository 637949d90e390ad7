"""Publishing and subscribing by spatial cell (key layout: :mod:`keys`, docs/zenoh.md "Spatial cells").

- :class:`CellPublisher`: an agent's state publisher and liveliness token, moved to the cell it flies into. The new
  cell's token and publisher are declared before the old ones are undeclared (one state later, that state going
  out in both cells), so a reader watching both never sees the agent vanish. The agent keeps its cell until it is
  ``CELL_HYSTERESIS_M`` outside it (no churn at a border).
- :class:`CellSubscriptions`: state + liveliness (history) subscribers for a set of cells, moved to a new set with
  the new subscribers declared before the old ones are undeclared (no gap).
- :func:`wanted_cells`: the cells a reader at ``x`` must hear to miss no neighbour within ``rho``: every cell within
  ``rho + CELL_HYSTERESIS_M + FOLLOW_MARGIN_M`` (a publisher may be that hysteresis outside its key's cell, the
  reader may fly the margin before its next move); a cell already heard is kept up to one margin farther.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from flycam_sitl.adapters.zenoh_bus import keys, session
from flycam_sitl.adapters.zenoh_bus.keys import Cell

CELL_HYSTERESIS_M = 0.5  # a publisher keeps its cell until it is this far outside it
FOLLOW_MARGIN_M = 1.0  # a reader's flight between two moves of its subscriptions stays below this

Callback = Callable[[Any], None]


def wanted_cells(x: Sequence[float], rho: float, size: float, current: set[Cell] | frozenset[Cell] = frozenset()
                 ) -> set[Cell]:  # fmt: skip
    """Cells to hear at ``x``: all within reach, plus those of ``current`` still within reach + one margin."""
    reach = rho + CELL_HYSTERESIS_M + FOLLOW_MARGIN_M
    out = keys.cells_near(x, reach, size)
    out.update(c for c in current if keys.cell_distance(x, c, size) <= reach + FOLLOW_MARGIN_M)
    return out


def moved(last: Sequence[float] | None, x: Sequence[float]) -> bool:
    """True when the subscriptions made at ``last`` must be moved for a reader now at ``x`` (it flew half the margin:
    the other half covers the time a new subscription takes to reach the router)."""
    if last is None:
        return True
    d2 = (x[0] - last[0]) ** 2 + (x[1] - last[1]) ** 2 + (x[2] - last[2]) ** 2
    return d2 > (0.5 * FOLLOW_MARGIN_M) ** 2


class CellPublisher:
    """Agent ``agent_id``'s states under the key of its cell, with a liveliness token per cell; ``traffic``: the
    traffic states of camera ``agent_id``'s vehicle instead (a bridge's, :func:`keys.traffic_state`), no token."""

    def __init__(self, z: Any, fleet: str, agent_id: int, size: float, traffic: bool = False) -> None:
        self._z = z
        self.traffic = traffic
        self.fleet = keys.check_fleet(fleet)
        self.agent_id = int(agent_id)
        self.size = float(size)
        self.cell: Cell | None = None
        self.moves = 0
        self._pub: Any = None
        self._token: Any = None
        self._old: tuple[Any, Any] | None = None  # the previous cell's publisher and token, for one more state

    def cell_for(self, x: Sequence[float]) -> Cell:
        """The cell to publish in at ``x``: the current one while within the hysteresis of it."""
        if self.cell is not None and keys.cell_distance(x, self.cell, self.size) <= CELL_HYSTERESIS_M:
            return self.cell
        return keys.cell_of(x, self.size)

    def put(self, payload: bytes, x: Sequence[float]) -> None:
        """Publish ``payload`` (the agent's state at ``x``) in its cell, moving there first if needed. The state that
        moves it goes out in both cells; the old cell's publisher and token go with the next state: a just declared
        publisher may not know its subscribers yet (its first samples could be lost)."""
        if self._old is not None:
            for entity in self._old:
                if entity is not None:
                    entity.undeclare()
            self._old = None
        cell = self.cell_for(x)
        if cell != self.cell:
            self._move(cell)
        self._pub.put(payload)
        if self._old is not None:
            self._old[0].put(payload)

    def _move(self, cell: Cell) -> None:
        if self.traffic:
            token = None
            pub = session.state_publisher(self._z, keys.traffic_state(self.fleet, cell, self.agent_id))
        else:
            token = self._z.liveliness().declare_token(keys.agent_alive(self.fleet, cell, self.agent_id))
            pub = session.state_publisher(self._z, keys.agent_state(self.fleet, cell, self.agent_id))
        if self._pub is not None:
            self._old = (self._pub, self._token)
        self._pub, self._token, self.cell = pub, token, cell
        self.moves += 1

    def _undeclare(self) -> None:
        for entity in (*(self._old or ()), self._pub, self._token):
            if entity is not None:
                entity.undeclare()
        self._pub = self._token = self._old = None

    def close(self) -> None:
        self._undeclare()
        self.cell = None

    def __enter__(self) -> CellPublisher:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


class CellSubscriptions:
    """State (agents' and traffic: :func:`keys.cell_states_in`) and liveliness subscribers of a set of cells of
    ``fleet``; ``on_dropped(cell)`` after one is left."""

    def __init__(self, z: Any, fleet: str, on_sample: Callback, on_liveliness: Callback,
                 on_dropped: Callable[[Cell], None] | None = None) -> None:  # fmt: skip
        self._z = z
        self.fleet = keys.check_fleet(fleet)
        self._on_sample = on_sample
        self._on_liveliness = on_liveliness
        self._on_dropped = on_dropped
        self._subs: dict[Cell, tuple[Any, Any]] = {}

    @property
    def cells(self) -> frozenset[Cell]:
        return frozenset(self._subs)

    def move_to(self, cells: set[Cell] | frozenset[Cell]) -> None:
        """Hear exactly ``cells``: the new ones are subscribed before the old ones are undeclared."""
        import zenoh

        for c in cells - self._subs.keys():
            live = self._z.liveliness().declare_subscriber(keys.agent_alive_in(self.fleet, c), self._on_liveliness,
                                                           history=True)  # fmt: skip
            sub = self._z.declare_subscriber(keys.cell_states_in(self.fleet, c), self._on_sample,
                                             allowed_origin=zenoh.Locality.ANY)  # fmt: skip
            self._subs[c] = (sub, live)
        for c in self._subs.keys() - cells:
            sub, live = self._subs.pop(c)
            sub.undeclare()
            live.undeclare()
            if self._on_dropped is not None:
                self._on_dropped(c)

    def close(self) -> None:
        for sub, live in self._subs.values():
            sub.undeclare()
            live.undeclare()
        self._subs.clear()


@contextmanager
def all_cells(z: Any, fleet: str, on_sample: Callback, on_liveliness: Callback) -> Iterator[None]:
    """Every agent's state and liveliness, whatever its cell, for the block's duration (target, view, recorder)."""
    import zenoh

    live = z.liveliness().declare_subscriber(keys.agent_alive_all(fleet), on_liveliness, history=True)
    sub = z.declare_subscriber(keys.agent_state_all(fleet), on_sample, allowed_origin=zenoh.Locality.ANY)
    try:
        yield
    finally:
        sub.undeclare()
        live.undeclare()
