"""apps/sitl/envelope.py's S-curve legs as the ArduCopter personality commands them (RTL's climb with the return as
its next leg): the command carries both profiles, the first leg is complete half way through the corner
(``first_leg_done``, AC_WPNav's s_finished for a fast waypoint), and the reference ends on the target."""

from __future__ import annotations

import numpy as np
import pytest

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.apps.sitl.envelope import FleetEnvelope, WaypointLeg
from flycam_sitl.core import scurve as sc
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.state import VehicleState

AF = load_airframe("x500")
JERK, SNAP = sc.wpnav_jerk_snap(1.0, 0.15)
LIMITS = sc.Limits(10.0, 2.5, 1.5, 2.5, 1.0, float(JERK), float(SNAP))
START, CLIMB, HOME = (40.0, 0.0, -10.0), (40.0, 0.0, -15.0), (0.0, 0.0, -15.0)


def _envelope() -> tuple[FleetEnvelope, VehicleState, Setpoint]:
    env = FleetEnvelope(1, AF)
    x = np.array([START])
    return env, VehicleState.hovering(x, AF.mass, AF.gravity), Setpoint.position(x)


def test_climb_then_return_is_one_command_and_the_climb_ends_half_way_through_the_corner() -> None:
    env, state, sp = _envelope()
    assert env.auto(0, HOME, leg=WaypointLeg(LIMITS, 0.0, CLIMB, 2.0, 5.0), origin=START)
    first, second = env.command.scurve[0].copy(), env.command.scurve_next[0].copy()
    assert first[sc.P_T_END] == pytest.approx(sc.plan(np.array([5.0]), sc.track_limits(np.array([[0, 0, -5.0]]),
                                                                                          LIMITS))[0, 0])  # fmt: skip
    assert second[sc.P_T_END] == pytest.approx(sc.plan(np.array([40.0]), LIMITS)[0, 0])
    assert not env.first_leg_done(0)
    dt, t, done_at = 0.01, 0.0, None
    while t < first[0] + second[0] + 1.0:
        env.frame(state, sp, dt)  # the vehicle held where it is: no lag term (time constant 0)
        t += dt
        if done_at is None and env.first_leg_done(0):
            done_at = t
    # the return starts 2 (2 tj + t2) before the climb's end; the climb is done half that later
    overlap = 2.0 * (2.0 * first[sc.P_TJ] + first[sc.P_T2])
    assert done_at == pytest.approx(first[0] - 0.5 * overlap, abs=0.02)
    assert np.array_equal(env.memory.trajectory[0, :3], HOME)
    assert bool(env.arrived(np.array([0]))[0])


def test_a_single_leg_is_done_at_the_end_of_its_time_and_a_plain_auto_clears_it() -> None:
    env, state, sp = _envelope()
    env.auto(0, CLIMB, leg=WaypointLeg(LIMITS), origin=START)
    assert env.command.scurve_next[0, 0] == 0.0
    t_end = env.command.scurve[0, 0]
    for _ in range(int(t_end / 0.01) - 2):
        env.frame(state, sp, 0.01)
    assert not env.first_leg_done(0)
    for _ in range(4):
        env.frame(state, sp, 0.01)
    assert env.first_leg_done(0)
    env.auto(0, START)  # a hold: PX4-style smoothing, no legs
    assert not env.command.scurve[0].any() and not env.first_leg_done(0)
