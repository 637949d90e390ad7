"""The agent's law input built on one row (goal_kinematics_one, MotionEstimate.update, target_at) is bit for bit
what the batched functions give: the law's results do not depend on which of them built its input."""

from __future__ import annotations

import numpy as np

from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.apps.agent.sensing import MAX_DIFF_S, MotionEstimate, target_at
from flycam_sitl.core.formation import goal_kinematics, goal_kinematics_one
from flycam_sitl.core.target import TargetState


def _same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype
    assert a.tobytes() == b.tobytes()  # bit for bit, signed zeros included


def test_one_slot_goals_and_heading_are_bit_for_bit_the_batched_ones() -> None:
    rng = np.random.default_rng(11)
    for k in range(1000):
        scale = 10.0 ** rng.uniform(-3, 3)
        yaw = rng.choice([0.0, -0.0, np.pi, -np.pi / 2, rng.uniform(-20, 20)])
        r, ra = (rng.choice([0.0, -0.0, rng.normal(0, 2)]) for _ in range(2))
        jerk = k % 3 == 0
        ts = TargetState(rng.normal(0, scale, (1, 3)), rng.normal(0, 3, (1, 3)), rng.normal(0, 2, (1, 3)),
                         np.array([yaw]), np.array([r]), np.array([ra]),
                         rng.normal(0, 1, (1, 3)) if jerk else None,
                         np.array([rng.normal()]) if jerk else None)  # fmt: skip
        offset = np.where(rng.random((1, 3)) < 0.2, 0.0, rng.normal(0, 8, (1, 3)))
        got, heading = goal_kinematics_one(ts, offset)
        want = goal_kinematics(ts, offset)
        for name in ("g", "v", "a", "v_t", "a_t", "j", "j_t"):
            _same(getattr(got, name), getattr(want, name))
        _same(heading, ts.heading)


def test_one_key_motion_update_is_update_many_of_that_key() -> None:
    rng = np.random.default_rng(12)
    one, many = MotionEstimate(), MotionEstimate()
    t = {k: 0.0 for k in range(4)}
    for _ in range(2000):
        key = int(rng.integers(0, 4))
        u = rng.random()
        # a new stamp (near, or farther than MAX_DIFF_S), the same stamp again, or an older one
        t[key] += 0.04 if u < 0.6 else MAX_DIFF_S + 0.01 if u < 0.7 else 0.0 if u < 0.85 else -0.05
        v = rng.choice([rng.normal(0, 1, 3), rng.normal(0, 100, 3), np.array([np.inf, 0.0, 0.0]), np.zeros(3)])
        with np.errstate(invalid="ignore"):  # inf velocities: both give the same finite zero
            a = one.update(key, t[key], v)
            b = many.update_many([key], np.array([t[key]]), np.asarray(v, np.float64)[None])[0]
        _same(a, b.copy())
    for name in ("_t", "_v", "_a"):
        _same(getattr(one, name), getattr(many, name))


def test_target_at_builds_what_from_arrays_builds() -> None:
    rng = np.random.default_rng(13)
    for _ in range(300):
        q = rng.normal(0, 1, 4)
        s = codec.TargetState(t=5.0, x=rng.normal(0, 9, 3), v=rng.normal(0, 2, 3), a=rng.normal(0, 1, 3),
                              q=q / np.linalg.norm(q), omega=rng.normal(0, 0.3, 3), size=np.array([4.0, 2.0, 1.5]),
                              alpha=rng.normal(0, 0.1, 3), t0=1.0, flags=codec.TARGET_STARTED)  # fmt: skip
        dt = float(rng.uniform(-0.3, 0.8))
        got = target_at(s, 5.0 + dt)
        want = TargetState.from_arrays(got.x[0], got.v[0], s.a, got.yaw[0], got.yaw_rate[0], got.yaw_acc[0])
        for name in ("x", "v", "a", "yaw", "yaw_rate", "yaw_acc"):
            _same(getattr(got, name), getattr(want, name))
        assert got.j is None and got.yaw_jerk is None
