"""A multi-agent host's law evaluation: its agents' law steps of one tick in ONE batched call.

Every hosted agent runs on its own thread, ticking on its own vehicle's telemetry; the fleet sends every vehicle's
telemetry of a frame together, so the agents of a host reach their law step within a few ms of each other. Each
posts its :class:`LawInput` and waits; the batch runs (on the thread that completes it) as soon as every agent that
evaluated in the last ``ACTIVE_S`` has posted, or ``window_s`` after the first post (a slow or holding agent never
delays the others by more than that), and each agent gets its own row back: bit-for-bit what its own call would
have given (core/formation_batch.py).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from flycam_sitl.core.formation import FormationCommand, FormationParams
from flycam_sitl.core.formation_batch import LawInput, formation_rows

ACTIVE_S = 0.5  # wall s: an agent that evaluated this recently is expected in the next batch
WINDOW_S = 0.004  # wall s: the longest an agent waits for the others of its batch


class _Slot:
    __slots__ = ("inp", "cmd", "done")

    def __init__(self, inp: LawInput) -> None:
        self.inp = inp
        self.cmd: FormationCommand | None = None
        self.done = threading.Event()  # set when ``cmd`` is there (or its batch failed)


class LawBatcher:
    """Combines the law steps of a host's agents into one :func:`formation_rows` call per tick. Each waiting agent
    waits on its own slot (woken alone when its row is there), not on one condition shared by the host's agents:
    a shared condition wakes every waiter to re-take one lock in turn, which cost a quarter of a 24-agent host's
    GIL time (py-spy, docs/agent.md "The full stack")."""

    def __init__(self, params: FormationParams, window_s: float = WINDOW_S, active_s: float = ACTIVE_S,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.params = params
        self.window_s = window_s
        self.active_s = active_s
        self._clock = clock
        self._lock = threading.Lock()
        self._pending: list[_Slot] = []
        self._seen: dict[int, float] = {}
        self.calls = 0  # batched calls made
        self.rows = 0  # law steps evaluated

    def for_agent(self, agent_id: int) -> Callable[[LawInput], FormationCommand]:
        """The evaluation to give agent ``agent_id`` (``Setpoints.evaluate``)."""
        return lambda inp: self.evaluate(agent_id, inp)

    def evaluate(self, agent_id: int, inp: LawInput) -> FormationCommand:
        slot = _Slot(inp)
        with self._lock:
            now = self._clock()
            self._seen[agent_id] = now
            self._pending.append(slot)
            expected = sum(1 for t in self._seen.values() if now - t <= self.active_s)
            batch = self._take() if len(self._pending) >= expected else None
        if batch is None and not slot.done.wait(self.window_s):
            with self._lock:  # the window passed: run what is pending, unless another agent already took it
                batch = self._take() if any(s is slot for s in self._pending) else None
        if batch is not None:
            self._run(batch)
        slot.done.wait()
        if slot.cmd is None:
            raise RuntimeError("the batched law evaluation of this tick failed (see the agent that ran it)")
        return slot.cmd

    def _take(self) -> list[_Slot]:
        """The pending batch (the lock is held)."""
        batch, self._pending = self._pending, []
        return batch

    def _run(self, batch: list[_Slot]) -> None:
        """Evaluate ``batch`` (outside the lock: the next tick's posts go on) and wake each of its agents."""
        try:
            cmds = formation_rows([s.inp for s in batch], self.params)
            for s, cmd in zip(batch, cmds, strict=True):
                s.cmd = cmd
            with self._lock:
                self.calls += 1
                self.rows += len(batch)
        finally:
            for s in batch:
                s.done.set()
