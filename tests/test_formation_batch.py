"""The batched law entry of multi-agent hosts: one call for many agents, each row bit-for-bit its own call."""

from __future__ import annotations

import threading
from dataclasses import fields

import numpy as np

from flycam_sitl.apps.agent.host_batch import LawBatcher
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


def test_host_batcher_evaluates_a_tick_of_its_agents_in_one_call() -> None:
    inputs = _inputs(8, seed=5)
    batcher = LawBatcher(P, window_s=0.05, active_s=60.0)
    got: dict[int, FormationCommand] = {}

    def tick() -> None:
        start = threading.Barrier(8)

        def agent(i: int) -> None:
            start.wait()
            got[i] = batcher.evaluate(i, inputs[i])

        threads = [threading.Thread(target=agent, args=(i,)) for i in range(8)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(30)

    tick()  # the first tick: the batcher learns who its agents are (it may run them in several calls)
    assert batcher.rows == 8
    calls0 = batcher.calls
    batcher.window_s = 10.0  # a long window: the batch is completed by its last agent, not by the clock
    tick()  # from then on all of them in one call
    assert batcher.calls == calls0 + 1  # the whole tick in ONE call
    assert batcher.rows == 16
    for i in range(8):
        _assert_same(_own(inputs[i]), got[i])


def test_a_failed_batch_wakes_every_agent_of_it_with_an_error() -> None:
    import dataclasses

    inputs = _inputs(2, seed=7)
    batcher = LawBatcher(P, window_s=0.01, active_s=60.0)
    for i in range(2):  # the batcher learns its two agents (one call each: agent 1 waits out the window)
        batcher.evaluate(i, inputs[i])
    batcher.window_s = 10.0  # from now on a batch is completed by its last agent
    broken = dataclasses.replace(inputs[1], x=np.zeros((1, 1, 2)))  # a position of the wrong shape
    errors: dict[int, BaseException] = {}

    def agent(i: int, inp: LawInput) -> None:
        try:
            batcher.evaluate(i, inp)
        except Exception as exc:  # noqa: BLE001 - recorded for the assertion
            errors[i] = exc

    first = threading.Thread(target=agent, args=(0, inputs[0]))
    first.start()
    while not batcher._pending:  # agent 0 waits for its batch
        threading.Event().wait(0.005)
    second = threading.Thread(target=agent, args=(1, broken))
    second.start()  # completes the batch, runs it, the law fails
    for th in (first, second):
        th.join(30)
        assert not th.is_alive()  # nobody hangs on a batch that failed
    assert isinstance(errors[0], RuntimeError) and "batched law evaluation" in str(errors[0])
    assert 1 in errors and not isinstance(errors[1], RuntimeError)  # the runner gets the law's own error
    assert batcher.rows == 2  # the failed call counted no rows
