"""Seeded faults on one MAVLink link: loss, latency, jitter, duplication and reordering of datagrams.

Each direction of a link (vehicle -> client, client -> vehicle) draws its own decisions from its own seeded
generator, one draw sequence per datagram, so the same seed and the same datagram sequence give the same faults.
Times are the caller's clock (the fleet passes its simulation clock: a 50 ms latency is 50 ms of simulated time at
any ``--speed``). Per datagram, in this order:

- lost with probability ``loss_pct``;
- delayed by ``latency_ms + U(0, jitter_ms)`` (datagrams with different delays may overtake each other);
- with probability ``reorder_pct`` held back a further :data:`REORDER_HOLD_MS`, so that the next ones overtake it;
- with probability ``duplicate_pct`` delivered twice (the copy 1 ms after the original).

A datagram is the unit, as on the wire: one datagram carries several MAVLink frames when the link batches them.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

REORDER_HOLD_MS = 30.0  # extra hold of a reordered datagram (3 fleet frames: the next telemetry overtakes it)
DUPLICATE_GAP_MS = 1.0  # the copy of a duplicated datagram arrives this much after the original
T = TypeVar("T")
MAX_HELD = 4096  # datagrams held per direction; beyond this the oldest-due are released (never unbounded memory)


@dataclass(frozen=True)
class LinkFaultSpec:
    """Fault settings of a link (both directions). All zero: a perfect link (the default)."""

    loss_pct: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate_pct: float = 0.0
    reorder_pct: float = 0.0

    def validate(self) -> list[str]:
        p: list[str] = []
        for name in ("loss_pct", "duplicate_pct", "reorder_pct"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 100.0):
                p.append(f"{name}: must be 0..100 %, got {v!r}")
        for name in ("latency_ms", "jitter_ms"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 10_000.0):
                p.append(f"{name}: must be 0..10000 ms, got {v!r}")
        return p

    @property
    def active(self) -> bool:
        return any(v > 0.0 for v in (self.loss_pct, self.latency_ms, self.jitter_ms, self.duplicate_pct,
                                     self.reorder_pct))  # fmt: skip


@dataclass
class FaultStats:
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    delayed: int = 0


class FaultyPath(Generic[T]):
    """One direction of a faulty link: ``push(data, now, tag)`` decides, ``due(now)`` releases in delivery order."""

    def __init__(self, spec: LinkFaultSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.stats = FaultStats()
        self._held: list[tuple[float, int, bytes, T]] = []
        self._n = 0

    def push(self, data: bytes, now: float, tag: T) -> list[tuple[bytes, T]]:
        """Apply the faults to one datagram; returns what is delivered at once (the rest is held)."""
        s = self.spec
        u = self.rng.random(4)  # always 4 draws per datagram: the sequence does not depend on earlier outcomes
        if u[0] * 100.0 < s.loss_pct:
            self.stats.lost += 1
            return []
        delay = s.latency_ms + u[1] * s.jitter_ms
        if u[2] * 100.0 < s.reorder_pct:
            delay += REORDER_HOLD_MS
            self.stats.reordered += 1
        copies = [delay]
        if u[3] * 100.0 < s.duplicate_pct:
            copies.append(delay + DUPLICATE_GAP_MS)
            self.stats.duplicated += 1
        now_out: list[tuple[bytes, T]] = []
        for d in copies:
            if d <= 0.0 and not self._held:
                now_out.append((data, tag))
            else:
                self.stats.delayed += 1
                heapq.heappush(self._held, (now + d * 1e-3, self._n, data, tag))
                self._n += 1
        if len(self._held) > MAX_HELD:
            now_out.extend(self.due(math.inf, len(self._held) - MAX_HELD))
        return now_out

    def due(self, now: float, limit: int | None = None) -> list[tuple[bytes, T]]:
        """Held datagrams whose time has come (all with ``now = inf``), in delivery order."""
        out: list[tuple[bytes, T]] = []
        held = self._held
        while held and held[0][0] <= now and (limit is None or len(out) < limit):
            _, _, data, tag = heapq.heappop(held)
            out.append((data, tag))
        return out

    def pending(self) -> int:
        return len(self._held)


class LinkFaults:
    """Both directions of one link's faults, from one seed (``seed`` is any numpy SeedSequence entropy)."""

    def __init__(self, spec: LinkFaultSpec, seed: int | list[int] | tuple[int, ...]) -> None:
        problems = spec.validate()
        if problems:
            raise ValueError("; ".join(problems))
        out_seed, in_seed = np.random.SeedSequence(seed).spawn(2)
        self.outgoing: FaultyPath[None] = FaultyPath(spec, np.random.default_rng(out_seed))
        self.incoming: FaultyPath[tuple[str, int]] = FaultyPath(spec, np.random.default_rng(in_seed))

    def set_spec(self, spec: LinkFaultSpec) -> None:
        """Change the settings (e.g. a SIM_LINK_* parameter); held datagrams keep their release times."""
        problems = spec.validate()
        if problems:
            raise ValueError("; ".join(problems))
        self.outgoing.spec = spec
        self.incoming.spec = spec

    def pending(self) -> bool:
        return bool(self.outgoing.pending() or self.incoming.pending())
