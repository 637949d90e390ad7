"""The core side of failures and stick modes: per-rotor motor health in the batched physics (identity when healthy,
a quad with a dead motor falls), the envelope's acceleration-only axes (ALTCTL's tilt), the GPS-fault estimate."""

from __future__ import annotations

import math

import numpy as np

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.apps.sitl.failures import (
    GPS_OFF_DRIFT_MPS,
    FailureState,
    FailureType,
    GpsFault,
    apply_motor,
    failed_estimate,
)
from flycam_sitl.core.pos_control import EnvelopeCommand, EnvelopeMemory, pos_control_inplace
from flycam_sitl.core.pos_params import PosControlParams
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.sim import advance, advance_inplace
from flycam_sitl.core.state import VehicleState

AF = load_airframe("x500")


def _hover(batch: int) -> tuple[VehicleState, Setpoint]:
    x0 = np.tile([0.0, 0.0, -20.0], (batch, 1))
    return VehicleState.hovering(x0, AF.mass, AF.gravity), Setpoint.position(x0)


def test_healthy_motors_are_the_identity_bit_for_bit() -> None:
    st, sp = _hover(3)
    st.data[:, 0] = (0.0, 1.0, -2.0)
    a = advance(st, sp, AF, 0.002, 200)
    b_state, b_sp = st.copy(), sp.copy()
    advance_inplace(b_state, b_sp, AF.packed(), 0.002, 200, motor_health=np.ones((3, 4)))
    assert np.array_equal(a.state.data, b_state.data) and np.array_equal(a.setpoint.data, b_sp.data)


def test_a_quad_that_loses_a_motor_falls_and_the_others_hover() -> None:
    st, sp = _hover(2)
    health = np.ones((2, 4))
    health[1, 0] = 0.0
    out = st.copy()
    advance_inplace(out, sp.copy(), AF.packed(), 0.002, 1500, motor_health=health)  # 3 s
    assert abs(out.x[0, 2] + 20.0) < 0.05  # healthy: still hovering at 20 m
    assert out.x[1, 2] > -5.0 or out.landed[1] > 0.5  # one rotor off: it fell (to the ground within 3 s)
    assert out.data[1, 18] < 1e-9  # that rotor's actual thrust decayed to zero through the motor lag
    try:
        advance_inplace(st, sp, AF.packed(), 0.002, 1, motor_health=np.ones((2, 3)))
    except ValueError as exc:
        assert "motor_health" in str(exc)
    else:
        raise AssertionError("wrong shape accepted")


def test_free_axes_fly_the_acceleration_alone() -> None:
    """ALTCTL: x/y acceleration-only (no velocity loop), z held: the vehicle tilts to atan(a / g) and keeps height."""
    st, base = _hover(1)
    params = PosControlParams.for_airframe(AF, 1)
    cmd, mem, out = EnvelopeCommand.create(1), EnvelopeMemory.create(1), Setpoint.zeros(1)
    acc = 9.81 * math.tan(math.radians(20.0))
    cmd.set_offboard(0, pos=(None, None, -20.0), vel=(0.0, 0.0, 0.0), acc=(acc, 0.0, 0.0), free=(True, True, False))
    p = params.packed()
    for _ in range(300):  # 3 s
        pos_control_inplace(st, cmd, base, p, mem, 0.01, out)
        advance_inplace(st, out, AF.packed(), 0.002, 5)
    tilt = math.degrees(math.acos(float(st.R[0, 2, 2])))
    assert abs(tilt - 20.0) < 2.0 and abs(st.x[0, 2] + 20.0) < 0.3
    assert st.v[0, 0] > 2.0 and mem.integral[0, 0] == 0.0  # accelerating north, no integral wind-up
    cmd.set_offboard(0, pos=(None, None, -20.0), vel=(0.0, 0.0, 0.0))  # not free: the velocity loop brakes
    for _ in range(500):
        pos_control_inplace(st, cmd, base, p, mem, 0.01, out)
        advance_inplace(st, out, AF.packed(), 0.002, 5)
    assert abs(st.v[0, 0]) < 0.2


def test_gps_faults_shape_the_reported_estimate() -> None:
    x = np.zeros((3, 3))
    faults = {1: GpsFault(FailureType.OFF, 10.0, (0.0, 0.0, 0.0)),
              2: GpsFault(FailureType.STUCK, 0.0, (5.0, 6.0, -7.0))}
    x[2] = (50.0, 60.0, -70.0)
    rep, gps = failed_estimate(faults, x, None, 12.0)
    assert rep[0].tolist() == [0.0, 0.0, 0.0] and x[2].tolist() == [50.0, 60.0, -70.0]  # input untouched
    assert np.allclose(rep[1, :2], np.multiply(GPS_OFF_DRIFT_MPS, 2.0)) and rep[2].tolist() == [5.0, 6.0, -7.0]
    assert gps is not None and gps[1][0] == 1 and gps[1][3] == 0 and gps[0][0] == 3 and gps[2][0] == 3
    assert failed_estimate({}, x, None, 1.0) == (x, None)
    s = FailureState()
    assert apply_motor(s, FailureType.OFF, 2) and s.motor_health().tolist() == [1.0, 0.0, 1.0, 1.0]
    assert apply_motor(s, FailureType.OFF, 0) and s.motors_off == 15
    assert apply_motor(s, FailureType.OK, 0) and s.motors_off == 0 and not apply_motor(s, FailureType.OFF, 5)
