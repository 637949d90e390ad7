"""The batched law entry of multi-agent hosts: one call for many agents, each row bit-for-bit its own call."""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from flycam_sitl.core.formation import FormationCommand, FormationParams, Neighbours, formation_command, goal_kinematics
from flycam_sitl.core.formation_batch import LawInput, formation_rows
from flycam_sitl.core.target import TargetState

P = FormationParams()


def _inputs(n: int, seed: int = 3) -> list[LawInput]:
    """n agents with their own times, targets, slots and 0..5 neighbours (some out of range, one non-finite)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = 1.0 + 0.04 * i + rng.uniform(0, 0.01)
        ts = TargetState.from_arrays(rng.normal(0, 3, 3), rng.normal(0, 1, 3), rng.normal(0, 0.3, 3),
                                     rng.uniform(-3, 3), rng.normal(0, 0.1), rng.normal(0, 0.01))  # fmt: skip
        m = i % 6
        rel = rng.normal(0, 5, (1, 1, m, 3))
        if m == 5:
            rel[0, 0, 4, 1] = np.nan
        nb = Neighbours(rel, rng.normal(0, 1, (1, 1, m, 3)), np.sum(rel * rel, axis=-1) <= P.rho**2)
        yaw = rng.uniform(-3, 3)
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])[None, None]  # noqa: N806
        out.append(LawInput(t, rng.uniform(0, 2), rng.normal(0, 10, (1, 1, 3)), rng.normal(0, 2, (1, 1, 3)), R,
                            goal_kinematics(ts, rng.normal(0, 6, (1, 3))), nb, ts.heading))  # fmt: skip
    return out


def _own(inp: LawInput) -> FormationCommand:
    return formation_command(inp.t, inp.x, inp.v, inp.R, inp.goals, inp.neighbours, inp.target_heading, P, t0=inp.t0)


def _assert_same(a: FormationCommand, b: FormationCommand) -> None:
    for f in fields(FormationCommand):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.shape == y.shape, f.name
        np.testing.assert_array_equal(x, y, err_msg=f.name)  # bit for bit, not approximately


def test_batched_rows_are_each_agents_own_call() -> None:
    inputs = _inputs(24)
    rows = formation_rows(inputs, P)
    assert len(rows) == 24
    for inp, row in zip(inputs, rows, strict=True):
        _assert_same(_own(inp), row)
    assert np.any(np.abs(np.concatenate([r.v_rep for r in rows])) > 0)  # neighbours did act
    assert formation_rows([], P) == []
