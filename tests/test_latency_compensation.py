"""The agent's latency compensation (apps/agent/sensing.py, setpoints.py; docs/agent.md "Latency compensation"):
the law evaluated at the instant its setpoint takes effect keeps two cameras that pass each other apart under the
full stack's lag, where the law fed the states as they arrived lets them collide.

Offline and deterministic: two vehicles (PX4's position-control envelope with lattice48's [autopilot_params] in front
of the Lee controller, the SITL's 100 Hz frame) flown by the law at 25 Hz through a transport that applies each
setpoint ``DELAY_S`` after the own state it was computed from and hands each agent its neighbour's state ``AGE_S``
old (issue 12 section 3: the lattice48 quiet runs measured 40-80 ms from stamp to effect, up to 170 ms, and
neighbour samples one to a few law periods old)."""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.zenoh_bus.codec import AgentState
from flycam_sitl.apps.agent.sensing import MAX_ACCEL, MotionEstimate, StampAge, ahead, relative_neighbours
from flycam_sitl.core.formation import Goals, formation_command
from flycam_sitl.core.pos_arrays import EnvelopeCommand, EnvelopeMemory, EnvelopeMode
from flycam_sitl.core.pos_control import pos_control_inplace
from flycam_sitl.core.pos_params import PosControlParams
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.sim import advance_inplace
from flycam_sitl.core.state import VehicleState

ROOT = Path(__file__).resolve().parent.parent
MISSION = load_mission(ROOT / "mission" / "lattice48_straight.toml")
AF = load_airframe(MISSION.airframe_path)
FRAME_S = 0.01  # the SITL fleet's frame
DELAY_S = 0.12  # own state -> setpoint in effect
AGE_S = 0.20  # age of the neighbour's state when the agent reads it
OWN = 7  # the own vehicle's key in the tests' motion estimates (the neighbours: 0 and 1)


def _goal(g: np.ndarray) -> Goals:
    z1, zt = np.zeros((1, 1, 3)), np.zeros((1, 1, 3))
    return Goals(g[None, None], z1, z1, zt, zt, z1, zt)


def _law_velocity(i: int, t: float, h: float, own: tuple[np.ndarray, np.ndarray, np.ndarray],
                  other: AgentState, goal: np.ndarray, motion: MotionEstimate | None) -> np.ndarray:
    """Camera i's v_d as its agent computes it at telemetry time t, looking ``h`` ahead (what Setpoints.law_input
    does; motion None: no compensation)."""
    x, v, r = own
    accel = None
    if motion is not None:
        x, v = ahead(x, v, motion.update(OWN, t, v), h)
        accel = motion.update(other.agent_id, other.t, other.v)[None]
    nb = relative_neighbours(t + h, x, v, [other], MISSION.law.rho, 0.0, np.random.default_rng(0), accel)
    cmd = formation_command(t + h, x[None, None], v[None, None], r[None, None], _goal(goal), nb,
                            np.array([[1.0, 0.0, 0.0]]), MISSION.law, t0=-10.0)
    return cmd.v_d[0, 0]


def _envelope() -> tuple[EnvelopeCommand, EnvelopeMemory, np.ndarray]:
    cmd = EnvelopeCommand.create(2)
    cmd.mode[:] = EnvelopeMode.OFFBOARD
    cmd.pos[:] = np.nan
    cmd.vel_used[:] = 1.0  # the agents' "va" setpoint: velocity (+ acceleration) only
    prm = PosControlParams.for_airframe(AF, 2, **dict(MISSION.autopilot_params))
    return cmd, EnvelopeMemory.create(2), prm.packed()


def pass_each_other(compensate: bool, offset: float = 0.3, span: float = 12.0, duration: float = 8.0) -> float:
    """Two cameras at rest ``span`` m apart whose goals are each other's start (``offset`` m aside, so they pass):
    the smallest centre distance (m) while they swap places."""
    x0 = np.array([[0.0, 0.0, -10.0], [span, offset, -10.0]])
    goals = np.array([[span, 0.0, -10.0], [0.0, offset, -10.0]])
    st = VehicleState.hovering(x0, AF.mass, AF.gravity)
    env, mem, prm = _envelope()
    sp = Setpoint.position(x0.copy(), np.zeros((2, 3)), np.zeros((2, 3)), np.tile([1.0, 0.0, 0.0], (2, 1)),
                           propagate=True)
    history: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=64)
    pending: deque[tuple[int, np.ndarray]] = deque()
    motions = [MotionEstimate(), MotionEstimate()]
    lag_frames, age_frames = round(DELAY_S / FRAME_S), round(AGE_S / FRAME_S)
    h = DELAY_S if compensate else 0.0
    closest = np.inf
    for f in range(round(duration / FRAME_S)):
        history.append((f * FRAME_S, st.x.copy(), st.v.copy(), st.R.copy()))
        if f % round(MISSION.dk / FRAME_S) == 0:
            t, x, v, r = history[-1]
            tn, xn, vn, _ = history[-1 - min(age_frames, len(history) - 1)]
            v_d = np.array([
                _law_velocity(i, t, h, (x[i], v[i], r[i]), AgentState(1 - i, tn, xn[1 - i], vn[1 - i]), goals[i],
                              motions[i] if compensate else None)
                for i in range(2)])  # fmt: skip
            pending.append((f + lag_frames, v_d))
        while pending and pending[0][0] <= f:
            env.vel[:] = pending.popleft()[1]
        pos_control_inplace(st, env, sp, prm, mem, FRAME_S, sp)
        advance_inplace(st, sp, AF.packed(), MISSION.dt, round(FRAME_S / MISSION.dt), True)
        closest = min(closest, float(np.linalg.norm(st.x[1] - st.x[0])))
    assert np.linalg.norm(st.x - goals, axis=1).max() < 0.5, "the cameras did not swap places"
    return closest


@pytest.mark.parametrize("offset", [0.2, 0.3])
def test_compensated_agents_pass_each_other_beyond_the_collision_distance(offset: float) -> None:
    without = pass_each_other(False, offset)
    with_ = pass_each_other(True, offset)
    assert without < MISSION.collision_distance_m - 0.1  # the lag alone makes the pair collide (0.67 / 0.83 m)...
    assert with_ >= MISSION.collision_distance_m + 0.1  # ...the compensation keeps them apart (1.15 / 1.22 m)
    assert with_ > without + 0.3


def test_motion_estimate_is_a_capped_finite_difference_per_body() -> None:
    m = MotionEstimate()
    np.testing.assert_array_equal(m.update(OWN, 1.0, np.array([1.0, 0.0, 0.0])), 0.0)  # one sample: no estimate
    np.testing.assert_allclose(m.update(OWN, 1.04, np.array([1.2, 0.0, -0.4])), [5.0, 0.0, -10.0])
    np.testing.assert_allclose(m.update(OWN, 1.04, np.array([9.0, 9.0, 9.0])), [5.0, 0.0, -10.0])  # same stamp
    np.testing.assert_allclose(m.update(3, 2.0, np.array([0.0, 0.0, 0.0])), 0.0)  # bodies are independent
    a = m.update(3, 2.04, np.array([0.0, 4.0, 0.0]))  # 100 m/s^2 measured: capped
    np.testing.assert_allclose(a, [0.0, MAX_ACCEL, 0.0])
    assert m.update(3, 2.5, np.array([0.0, 0.0, 0.0])) @ np.ones(3) == 0.0  # samples too far apart: no estimate
    m.forget({3})
    np.testing.assert_array_equal(m.update(OWN, 1.08, np.array([7.0, 0.0, 0.0])), 0.0)  # forgotten: starts afresh
    np.testing.assert_allclose(m.update_many([OWN, 3], np.array([1.12, 2.54]), np.array([[7.4, 0.0, 0.0],
                                                                                       [0.0, 0.0, 0.2]])),
                               [[10.0, 0.0, 0.0], [0.0, 0.0, 5.0]])  # several bodies in one call
    with pytest.raises(ValueError):
        m.update(-1, 3.0, np.zeros(3))


def test_neighbours_are_moved_with_their_acceleration_when_it_is_given() -> None:
    s = AgentState(2, 10.0, np.array([4.0, 0.0, -7.0]), np.array([1.0, 0.0, 0.0]))
    me = np.array([0.0, 0.0, -7.0])
    nb = relative_neighbours(10.1, me, np.zeros(3), [s], 8.0, 0.0, np.random.default_rng(0),
                             np.array([[2.0, 0.0, 0.0]]))
    np.testing.assert_allclose(nb.rel_pos[0, 0, 0], [4.0 + 0.1 + 0.5 * 2.0 * 0.01, 0.0, 0.0])
    np.testing.assert_allclose(nb.rel_vel[0, 0, 0], [1.2, 0.0, 0.0])
    plain = relative_neighbours(10.1, me, np.zeros(3), [s], 8.0, 0.0, np.random.default_rng(0))
    np.testing.assert_allclose(plain.rel_pos[0, 0, 0], [4.1, 0.0, 0.0])
    np.testing.assert_allclose(plain.rel_vel[0, 0, 0], [1.0, 0.0, 0.0])


def test_stamp_age_counts_the_time_a_datagram_waited_to_be_read() -> None:
    age = StampAge(window_s=0.5)
    assert age.age(10.00, 10.00, 100.000, 1.0, 100.004) == pytest.approx(0.004)
    assert age.age(10.04, 10.04, 100.040, 1.0, 100.045) == pytest.approx(0.005)  # read on time: only the law's time
    # the next stamp sat 70 ms in the buffer (read at 100.150 with the agent's thread starved): 72 ms old, not 2
    assert age.age(10.08, 10.08, 100.150, 1.0, 100.152) == pytest.approx(0.072)
    # at --speed 2 the vehicle clock runs twice as fast
    fast = StampAge()
    fast.age(5.0, 5.0, 50.0, 2.0, 50.0)
    assert fast.age(5.08, 5.08, 50.06, 2.0, 50.07) == pytest.approx(0.06)
    # pairs older than the window no longer count (a rate error cannot build up)
    assert age.age(11.00, 11.00, 101.5, 1.0, 101.5) == pytest.approx(0.0)
