"""Invariants of the batched rigid body, mixer and ground contact (issue 2)."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.core import layout, mixer, so3
from flycam_sitl.core.setpoint import Mode, Setpoint
from flycam_sitl.core.sim import advance, advance_inplace, integrate_wrench
from flycam_sitl.core.state import VehicleState

AF = load_airframe("lee2010")
P = AF.packed()
DT = 0.002


def test_free_fall_accelerates_at_g() -> None:
    st = VehicleState.create(np.array([[0.0, 0.0, -100.0]]))
    out = integrate_wrench(st, np.zeros(4), AF, DT, 1000)  # 2 s, zero thrust
    assert out.v[0] == pytest.approx([0.0, 0.0, AF.gravity * 2.0], abs=1e-12)
    assert out.x[0, 2] == pytest.approx(-100.0 + 0.5 * AF.gravity * 4.0, abs=1e-9)


def test_free_fall_through_the_full_stack_with_rotors_off() -> None:
    st = VehicleState.create(np.array([[0.0, 0.0, -100.0]]))
    sp = Setpoint.zeros(1)
    sp.mode[:] = Mode.RATES
    sp.thrust[:] = 0.0
    res = advance(st, sp, AF, DT, 500, ground=True)
    assert res.state.v[0, 2] == pytest.approx(AF.gravity * 1.0, rel=1e-9)
    assert not res.state.landed[0]


def test_hover_needs_exactly_mg_and_stays_put() -> None:
    x0 = np.array([[1.0, -2.0, -5.0]])
    st = VehicleState.hovering(x0, AF.mass, AF.gravity)
    res = advance(st, Setpoint.position(x0), AF, DT, 5000)
    assert res.wrench_cmd[0, 0] == pytest.approx(AF.mass * AF.gravity, rel=1e-12)
    assert np.abs(res.wrench_cmd[0, 1:]).max() < 1e-12
    assert np.abs(res.state.x - x0).max() < 1e-9
    assert res.rotor_cmd[0] == pytest.approx([AF.mass * AF.gravity / 4] * 4, rel=1e-12)


def _tumbling(batch: int = 1) -> VehicleState:
    rng = np.random.default_rng(3)
    om = rng.normal(0.0, 2.0, (batch, 3))
    return VehicleState.create(np.zeros((batch, 3)), R=so3.euler_to_R(0.3, -0.2, 1.0), omega=om)


def _momentum_energy(st: VehicleState) -> tuple[np.ndarray, np.ndarray]:
    j = np.asarray(AF.inertia)
    jom = st.omega @ j.T
    h = np.einsum("bij,bj->bi", st.R, jom)  # world-frame angular momentum
    e = 0.5 * np.einsum("bi,bi->b", st.omega, jom)
    return h, e


@pytest.mark.slow
def test_torque_free_tumbling_conserves_momentum_and_energy() -> None:
    st = _tumbling(4)
    h0, e0 = _momentum_energy(st)
    out = integrate_wrench(st, np.zeros(4), AF, DT, 5000)  # 10 s
    h1, e1 = _momentum_energy(out)
    assert np.max(np.linalg.norm(h1 - h0, axis=1) / np.linalg.norm(h0, axis=1)) < 1e-6
    assert np.max(np.abs(e1 - e0) / e0) < 1e-6
    # the motion really is a tumble (intermediate axis), not a trivial spin
    assert np.max(np.abs(out.omega - st.omega)) > 0.1


def test_rotation_stays_orthonormal_after_a_million_steps() -> None:
    out = integrate_wrench(_tumbling(1), np.zeros(4), AF, DT, 1_000_000)
    assert so3.orthonormality_error(out.R[0]) < 1e-9
    assert np.linalg.det(out.R[0]) == pytest.approx(1.0, abs=1e-12)


def _random_fleet(batch: int, seed: int = 0) -> tuple[VehicleState, Setpoint]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-5, 5, (batch, 3))
    x[:, 2] = rng.uniform(-10, -2, batch)
    st = VehicleState.create(x, v=rng.normal(0, 1, (batch, 3)),
                             R=so3.euler_to_R(*rng.uniform(-0.5, 0.5, (3, batch))),
                             omega=rng.normal(0, 0.5, (batch, 3)), rotor=np.full((batch, 4), 10.0))
    sp = Setpoint.position(x + rng.normal(0, 2, (batch, 3)), v_d=rng.normal(0, 1, (batch, 3)),
                           a_d=rng.normal(0, 0.5, (batch, 3)), propagate=True)
    sp.b1_d[:] = np.column_stack([np.cos(rng.uniform(0, 6, batch)), np.sin(rng.uniform(0, 6, batch)),
                                  np.zeros(batch)])
    # a few vehicles in the other modes
    sp.data[::3, 0] = Mode.ATTITUDE
    sp.R_d[::3] = so3.euler_to_R(0.2, 0.1, 0.5)
    sp.thrust[::3] = AF.mass * AF.gravity
    sp.data[1::5, 0] = Mode.RATES
    sp.omega_d[1::5] = [0.1, -0.2, 0.3]
    sp.thrust[1::5] = AF.mass * AF.gravity * 1.1
    return st, sp


def test_batch_equals_single_runs() -> None:
    st, sp = _random_fleet(16)
    batch = advance(st, sp, AF, DT, 500)
    for b in range(16):
        single = advance(st.take(b), Setpoint(sp.data[b:b + 1].copy()), AF, DT, 500)
        np.testing.assert_allclose(single.state.data[0], batch.state.data[b], rtol=0, atol=1e-12)
        np.testing.assert_allclose(single.setpoint.data[0], batch.setpoint.data[b], rtol=0, atol=1e-12)


def test_parallel_kernel_equals_serial_kernel() -> None:
    st, sp = _random_fleet(64, seed=1)
    a = advance(st, sp, AF, DT, 200, parallel=False)
    b = advance(st, sp, AF, DT, 200, parallel=True)
    assert np.array_equal(a.state.data, b.state.data)


def test_one_call_of_n_steps_equals_n_calls() -> None:
    st, sp = _random_fleet(8, seed=2)
    once = advance(st, sp, AF, DT, 50)
    st2, sp2 = st.copy(), sp.copy()
    for _ in range(50):
        advance_inplace(st2, sp2, P, DT, 1)
    assert np.array_equal(once.state.data, st2.data)


def test_propagated_reference_moves_with_its_velocity() -> None:
    sp = Setpoint.position(np.array([[0.0, 0.0, -5.0]]), v_d=np.array([[2.0, 0.0, 0.0]]),
                           a_d=np.array([[0.0, 1.0, 0.0]]), propagate=True)
    st = VehicleState.hovering(np.array([[0.0, 0.0, -5.0]]), AF.mass, AF.gravity)
    res = advance(st, sp, AF, DT, 500)  # 1 s
    np.testing.assert_allclose(res.setpoint.x_d[0], [2.0, 0.5, -5.0], atol=1e-9)
    np.testing.assert_allclose(res.setpoint.v_d[0], [2.0, 1.0, 0.0], atol=1e-9)


def test_vehicles_start_landed_and_cannot_sink() -> None:
    st = VehicleState.on_ground(np.zeros((2, 3)), yaw=[0.0, 1.0])
    assert st.landed.all()
    sp = Setpoint.position(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0]]))  # second one asks to go underground
    sp.b1_d[1] = [math.cos(1.0), math.sin(1.0), 0.0]
    res = advance(st, sp, AF, DT, 1000)
    assert res.state.landed.all()
    assert np.all(res.state.x[:, 2] == 0.0)
    assert np.all(res.state.v == 0.0)
    assert so3.R_to_euler(res.state.R[1])[2] == pytest.approx(1.0, abs=1e-9)  # heading kept


def test_take_off_clears_landed_flag_and_lands_again() -> None:
    st = VehicleState.on_ground(np.zeros((1, 3)))
    up = advance(st, Setpoint.position(np.array([[0.0, 0.0, -2.0]])), AF, DT, 2000)
    assert not up.state.landed[0]
    assert up.state.x[0, 2] == pytest.approx(-2.0, abs=0.05)
    down = advance(up.state, Setpoint.position(np.array([[0.0, 0.0, 0.5]])), AF, DT, 3000)
    assert down.state.landed[0] and down.state.x[0, 2] == 0.0


def test_mixer_inverts_eq12_when_feasible() -> None:
    rotors = np.array([[9.0, 11.0, 10.0, 12.0]])
    w = mixer.wrench(P, rotors)
    # eq. 12 by hand
    d, c = AF.arm_length, AF.c_tau
    f1, f2, f3, f4 = rotors[0]
    assert w[0] == pytest.approx([f1 + f2 + f3 + f4, d * (f4 - f2), d * (f1 - f3), c * (-f1 + f2 - f3 + f4)])
    back, clipped = mixer.mix_batch(P, w)
    np.testing.assert_allclose(back, rotors, atol=1e-12)
    assert not clipped[0]


def test_mixer_clips_infeasible_wrench_and_says_so() -> None:
    w = np.array([[200.0, 0.0, 0.0, 0.0],  # more than 4 f_max
                  [10.0, 5.0, 0.0, 0.0],  # roll moment beyond what 10 N allows
                  [AF.mass * AF.gravity, 0.0, 0.0, 1.0],  # yaw beyond c_tau f: yaw is cut first
                  [np.nan, 0.0, 0.0, 0.0]])
    u, clipped = mixer.mix_batch(P, w)
    assert clipped.all()
    assert np.all((u >= 0.0) & (u <= AF.rotor_max_thrust))
    assert mixer.wrench(P, u[2:3])[0, 0] == pytest.approx(AF.mass * AF.gravity)  # collective kept
    assert mixer.wrench(P, u[1:2])[0, 1] == pytest.approx(5.0)  # roll kept by raising the collective
    assert np.all(u[3] == 0.0)


def test_motor_lag_is_first_order() -> None:
    af = dataclasses.replace(AF, motor_time_constant=0.05)
    x0 = np.array([[0.0, 0.0, -10.0]])
    st = VehicleState.create(x0, rotor=np.zeros((1, 4)))
    sp = Setpoint.zeros(1)
    sp.mode[:] = Mode.RATES  # zero rates, constant collective: a constant command for every rotor
    sp.thrust[:] = 40.0
    res = advance(st, sp, af, DT, 25)  # one time constant
    np.testing.assert_allclose(res.rotor_cmd[0], 10.0)
    np.testing.assert_allclose(res.state.rotor[0], 10.0 * (1 - math.exp(-1)), rtol=1e-12)


def test_nan_setpoint_keeps_state_finite() -> None:
    st, sp = _random_fleet(4)
    sp.x_d[1] = np.nan
    sp.thrust[0] = np.inf
    res = advance(st, sp, AF, DT, 100)
    assert res.state.is_finite().all()
    assert res.saturated[1]
    np.testing.assert_array_equal(res.state.data[2:], advance(st.take(slice(2, 4)), Setpoint(sp.data[2:].copy()),
                                                              AF, DT, 100).state.data)


@pytest.mark.parametrize(
    ("table", "size"),
    [(layout.AIRFRAME_FIELDS, layout.P_SIZE), (layout.STATE_FIELDS, layout.STATE_SIZE),
     (layout.SETPOINT_FIELDS, layout.SETPOINT_SIZE)],
    ids=["airframe", "state", "setpoint"],
)
def test_each_packed_layout_is_contiguous_without_overlap_and_fills_its_row(
    table: tuple[tuple[str, int, int], ...], size: int
) -> None:
    names = [name for name, _, _ in table]
    assert len(set(names)) == len(names)
    end = 0
    for name, offset, width in sorted(table, key=lambda f: f[1]):
        assert offset == end, f"{name} starts at {offset}, the previous field ends at {end}"
        assert width >= 1
        end = offset + width
    assert end == size == sum(width for _, _, width in table)


def test_packed_rows_put_each_field_at_its_table_offset() -> None:
    p = AF.packed()
    assert p.shape == (layout.P_SIZE,)
    fields = {name: p[layout.block(offset, width)] for name, offset, width in layout.AIRFRAME_FIELDS}
    assert fields["mass"][0] == AF.mass and fields["gravity"][0] == AF.gravity
    np.testing.assert_array_equal(fields["J"].reshape(3, 3), np.asarray(AF.inertia))
    np.testing.assert_array_equal(fields["alloc"].reshape(4, 4), AF.allocation())
    np.testing.assert_allclose(fields["alloc_inv"].reshape(4, 4) @ AF.allocation(), np.eye(4), atol=1e-12)
    assert (fields["k_x"][0], fields["k_Omega"][0], fields["f_max"][0]) == (
        AF.gains.k_x, AF.gains.k_Omega, AF.rotor_max_thrust)
    st = VehicleState.create(np.array([[1.0, 2.0, 3.0]]), v=np.array([4.0, 5.0, 6.0]), omega=np.array([7.0, 8, 9]),
                             rotor=np.array([1.5, 2.5, 3.5, 4.5]), landed=np.array([True]))
    row = {name: st.data[0, layout.block(offset, width)] for name, offset, width in layout.STATE_FIELDS}
    assert row["x"].tolist() == [1, 2, 3] and row["v"].tolist() == [4, 5, 6] and row["omega"].tolist() == [7, 8, 9]
    assert row["rotor"].tolist() == [1.5, 2.5, 3.5, 4.5] and row["landed"].tolist() == [1.0]
    assert row["R"].tolist() == np.eye(3).reshape(9).tolist()
    sp = Setpoint.position(np.array([[1.0, 2.0, 3.0]]), v_d=np.array([[4.0, 5.0, 6.0]]), propagate=True)
    q = {name: sp.data[0, layout.block(offset, width)] for name, offset, width in layout.SETPOINT_FIELDS}
    assert q["x_d"].tolist() == [1, 2, 3] and q["v_d"].tolist() == [4, 5, 6] and q["propagate"].tolist() == [1.0]
    assert q["b1_d"].tolist() == [1, 0, 0] and q["mode"].tolist() == [float(Mode.POSITION)]


def test_kernels_index_packed_rows_by_name_only() -> None:
    core = Path(layout.__file__).parent
    bare = re.compile(r"\b[pqs]\[\d")
    for name in ("controller.py", "dynamics.py", "mixer.py", "sim.py"):
        hits = [line for line in (core / name).read_text().splitlines() if bare.search(line)]
        assert hits == [], f"{name} indexes a packed row by number: {hits}"
