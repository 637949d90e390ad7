"""The formation law for many independent cameras in ONE call: a multi-agent host's agents, one row each.

Every agent has its own time, initialisation time, target estimate (extrapolated to its own time) and neighbour set
(M_i neighbours), so the host cannot pass them as one team; it passes them as B = n agents of N = 1 camera each,
the neighbour axis padded to max M_i with ``valid = False`` entries. The law is row-wise and a masked neighbour adds
an exact 0.0 (core/forces.py sums in index order), so each row is bit-for-bit the single-agent call
(tests/test_formation_batch.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core.formation import FormationCommand, FormationParams, Goals, Neighbours, formation_command

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class LawInput:
    """One agent's inputs of :func:`core.formation.formation_command`, shaped for B = N = 1."""

    t: float
    t0: float
    x: F64  # (1, 1, 3)
    v: F64  # (1, 1, 3)
    R: F64  # (1, 1, 3, 3)  # noqa: N815
    goals: Goals  # (1, 1, 3) each
    neighbours: Neighbours  # (1, 1, M, ...)
    target_heading: F64  # (1, 3)


def _pad(nb: Neighbours, m: int) -> Neighbours:
    k = nb.valid.shape[-1]
    if k == m:
        return nb
    pos = np.zeros((1, 1, m, 3))
    vel = np.zeros((1, 1, m, 3))
    valid = np.zeros((1, 1, m), dtype=bool)
    pos[:, :, :k], vel[:, :, :k], valid[:, :, :k] = nb.rel_pos, nb.rel_vel, nb.valid
    return Neighbours(pos, vel, valid)


def formation_rows(inputs: Sequence[LawInput], params: FormationParams) -> list[FormationCommand]:
    """The law for every input in one batched call; one (B = N = 1) command per input, in order."""
    if not inputs:
        return []
    m = max(i.neighbours.valid.shape[-1] for i in inputs)
    nbs = [_pad(i.neighbours, m) for i in inputs]
    neighbours = Neighbours(np.concatenate([n.rel_pos for n in nbs]), np.concatenate([n.rel_vel for n in nbs]),
                            np.concatenate([n.valid for n in nbs]))  # fmt: skip
    goals = Goals(**{f.name: np.concatenate([getattr(i.goals, f.name) for i in inputs]) for f in fields(Goals)})
    cmd = formation_command(
        np.array([i.t for i in inputs]), np.concatenate([i.x for i in inputs]), np.concatenate([i.v for i in inputs]),
        np.concatenate([i.R for i in inputs]), goals, neighbours, np.concatenate([i.target_heading for i in inputs]),
        params, t0=np.array([i.t0 for i in inputs]),
    )
    return [FormationCommand(**{f.name: getattr(cmd, f.name)[k : k + 1] for f in fields(FormationCommand)})
            for k in range(len(inputs))]  # fmt: skip
