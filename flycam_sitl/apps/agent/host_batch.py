"""A multi-agent host's law evaluation: the law steps of one wake-up of its I/O loop in ONE batched call.

The host's I/O loop (:mod:`host_loop`) ticks every agent with fresh telemetry in turn; an agent in FORMATION prepares
its law input (:meth:`Setpoints.law_input`: own state, sensed neighbours, the target at its own time) and posts it
here instead of evaluating it (:class:`BatchedSetpoints`); when the loop has ticked them all, :meth:`TickBatch.run`
evaluates the posted steps in one :func:`formation_rows` call (each row bit for bit the agent's own call,
core/formation_batch.py) and sends each agent's setpoint through its own :meth:`Setpoints.send`, as the agent's own
call would have. No thread waits for another: the batch is what one wake-up found due.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable
from flycam_sitl.apps.agent.setpoints import Setpoints
from flycam_sitl.core.formation import FormationParams
from flycam_sitl.core.formation_batch import LawInput, formation_rows

log = logging.getLogger("flycam_sitl.agent.host")


@dataclass(frozen=True)
class _Post:
    key: int  # the agent's id
    setpoints: Setpoints
    link: VehicleLink
    inp: LawInput


class TickBatch:
    """The law steps posted during one wake-up of a host's I/O loop, evaluated and sent by :meth:`run`."""

    def __init__(self, params: FormationParams) -> None:
        self.params = params
        self._posts: list[_Post] = []
        self.calls = 0  # batched calls made
        self.rows = 0  # law steps evaluated

    def post(self, key: int, setpoints: Setpoints, link: VehicleLink, inp: LawInput) -> None:
        self._posts.append(_Post(key, setpoints, link, inp))

    def __len__(self) -> int:
        return len(self._posts)

    def run(self) -> dict[int, Exception]:
        """Evaluate the posted steps in one call and send each agent's setpoint; the failures by agent id (a failed
        call fails every agent of it, a failed send only its agent)."""
        posts, self._posts = self._posts, []
        if not posts:
            return {}
        try:
            cmds = formation_rows([p.inp for p in posts], self.params)
        except Exception as exc:  # noqa: BLE001 - handed to every agent of the batch (its thread re-raises it)
            log.error("host: the batched law call of %d agents failed: %s", len(posts), exc)
            return {p.key: exc for p in posts}
        self.calls += 1
        self.rows += len(posts)
        failed: dict[int, Exception] = {}
        for p, cmd in zip(posts, cmds, strict=True):
            try:
                p.setpoints.send(p.link, p.inp.t, cmd)
            except Exception as exc:  # noqa: BLE001 - this agent's failure (a non-finite setpoint, a socket error)
                failed[p.key] = exc
        return failed


class BatchedSetpoints(Setpoints):
    """An agent's :class:`Setpoints` whose law step joins :attr:`batch` while a host's I/O loop serves the agent
    (``batch`` None: the agent's own call, as a stand-alone agent)."""

    batch: TickBatch | None = None
    key: int = -1

    @classmethod
    def like(cls, setpoints: Setpoints, key: int) -> BatchedSetpoints:
        """The same setpoints (same state, same random generator) that can join a batch."""
        out = cls.__new__(cls)
        out.__dict__.update(setpoints.__dict__)
        out.key = key
        return out

    def formation(self, link: VehicleLink, table: NeighbourTable, target: codec.TargetState) -> None:
        if self.batch is None:
            super().formation(link, table, target)
            return
        self.batch.post(self.key, self, link, self.law_input(link, table, target))
