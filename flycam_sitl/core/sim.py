"""One batched simulation step: controller -> mixer -> motor lag -> RK4 rigid body -> ground contact.

This is the single implementation of the vehicle that the SITL fleet, the campaign and the tests share. The kernel
loops over vehicles (numba, optionally multi-threaded for large batches) and keeps each vehicle's temporaries on the
stack; every vehicle is computed by the same sequence of floating-point operations whatever the batch size, so a
batch of B vehicles reproduces B single-vehicle runs bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import prange
from numpy.typing import NDArray

from flycam_sitl.core._jit import inline_jit, kernel_jit, parallel_jit
from flycam_sitl.core.airframe import Airframe
from flycam_sitl.core.controller import attitude_moment, position_control, rate_moment
from flycam_sitl.core.dynamics import level_with_yaw, rk4_step
from flycam_sitl.core.layout import (
    P_ALLOC,
    P_TAU_MOTOR,
    Q_A_D,
    Q_B1_D,
    Q_B1_D_DDOT,
    Q_B1_D_DOT,
    Q_J_D,
    Q_MODE,
    Q_OMEGA_D,
    Q_PROPAGATE,
    Q_R_D,
    Q_S_D,
    Q_THRUST,
    Q_V_D,
    Q_X_D,
    S_LANDED,
    S_OMEGA,
    S_R,
    S_ROTOR,
    S_V,
    S_X,
)
from flycam_sitl.core.mixer import mix
from flycam_sitl.core.setpoint import Mode, Setpoint
from flycam_sitl.core.state import VehicleState
from flycam_sitl.core.vec3 import Mat, Vec, axpy, mat_at, put_mat, put_vec, vec_at

F64 = NDArray[np.float64]

#: batches at least this large use the multi-threaded kernel
PARALLEL_THRESHOLD = 512
# setpoint modes as plain ints: compile-time constants in the kernel
_POSITION = int(Mode.POSITION)
_ATTITUDE = int(Mode.ATTITUDE)


@dataclass
class StepResult:
    """What :func:`advance` returns: the new state, the (propagated) setpoint, and the last rotor commands."""

    state: VehicleState
    setpoint: Setpoint
    rotor_cmd: F64  # (B, 4) commanded rotor thrusts (N) of the last step, after clipping
    saturated: NDArray[np.bool_]  # (B,) any rotor command was clipped during the call
    wrench_cmd: F64  # (B, 4) the controller's (f, M1, M2, M3) of the last step, before clipping


@inline_jit
def _store(s: F64, x: Vec, v: Vec, R: Mat, om: Vec) -> None:  # noqa: N803
    """Write a rigid-body state back into its packed row."""
    put_vec(s, S_X, x)
    put_vec(s, S_V, v)
    put_mat(s, S_R, R)
    put_vec(s, S_OMEGA, om)


@inline_jit
def _rotor_wrench(p: F64, r0: float, r1: float, r2: float, r3: float) -> tuple[float, Vec]:
    """Eq. 12 (row-major at P_ALLOC): the (f, M) of the actual rotor thrusts."""
    a = P_ALLOC
    fa = p[a] * r0 + p[a + 1] * r1 + p[a + 2] * r2 + p[a + 3] * r3
    ma = (
        p[a + 4] * r0 + p[a + 5] * r1 + p[a + 6] * r2 + p[a + 7] * r3,
        p[a + 8] * r0 + p[a + 9] * r1 + p[a + 10] * r2 + p[a + 11] * r3,
        p[a + 12] * r0 + p[a + 13] * r1 + p[a + 14] * r2 + p[a + 15] * r3,
    )
    return fa, ma


@inline_jit
def _vehicle(
    s: F64, q: F64, p: F64, dt: float, n_steps: int, ground: bool, alpha: float, cmd: F64, wr: F64, wind: F64,
    health: F64,
) -> bool:
    """Advance one vehicle (state row ``s``, setpoint row ``q``, wind ``wind`` (3,) held) in place; returns whether a
    rotor was clipped. ``health`` (4,) scales each rotor's thrust command (1 = healthy, 0 = motor off: a failure)."""
    w = (wind[0], wind[1], wind[2])
    x = vec_at(s, S_X)
    v = vec_at(s, S_V)
    R = mat_at(s, S_R)  # noqa: N806
    om = vec_at(s, S_OMEGA)
    r0, r1, r2, r3 = s[S_ROTOR], s[S_ROTOR + 1], s[S_ROTOR + 2], s[S_ROTOR + 3]
    landed = s[S_LANDED]
    mode = int(q[Q_MODE])
    clipped_any = False
    u0 = u1 = u2 = u3 = 0.0
    f = 0.0
    M = (0.0, 0.0, 0.0)  # noqa: N806
    for _ in range(n_steps):
        if mode == _POSITION:
            f, M, _rc = position_control(  # noqa: N806
                p, x, v, R, om, vec_at(q, Q_X_D), vec_at(q, Q_V_D), vec_at(q, Q_A_D), vec_at(q, Q_J_D),
                vec_at(q, Q_S_D), vec_at(q, Q_B1_D), vec_at(q, Q_B1_D_DOT), vec_at(q, Q_B1_D_DDOT),
            )
        elif mode == _ATTITUDE:
            f = q[Q_THRUST]
            M = attitude_moment(p, R, om, mat_at(q, Q_R_D), vec_at(q, Q_OMEGA_D), (0.0, 0.0, 0.0))  # noqa: N806
        else:
            f = q[Q_THRUST]
            M = rate_moment(p, om, vec_at(q, Q_OMEGA_D))  # noqa: N806
        u0, u1, u2, u3, clipped = mix(p, f, M[0], M[1], M[2])
        clipped_any = clipped_any or clipped
        u0, u1, u2, u3 = u0 * health[0], u1 * health[1], u2 * health[2], u3 * health[3]
        r0 += alpha * (u0 - r0)
        r1 += alpha * (u1 - r1)
        r2 += alpha * (u2 - r2)
        r3 += alpha * (u3 - r3)
        fa, ma = _rotor_wrench(p, r0, r1, r2, r3)
        x, v, R, om = rk4_step(p, x, v, R, om, fa, ma, dt, w)  # noqa: N806
        if ground and x[2] >= 0.0:
            # inelastic contact with the ground plane z = 0: the vehicle rests flat, keeping its heading
            x = (x[0], x[1], 0.0)
            v = (0.0, 0.0, 0.0)
            om = (0.0, 0.0, 0.0)
            R = level_with_yaw(R)  # noqa: N806
            landed = 1.0
        else:
            landed = 0.0
        if mode == _POSITION and q[Q_PROPAGATE] > 0.5:
            # kinematic propagation of the reference between setpoint updates
            xd = axpy(dt, vec_at(q, Q_V_D), axpy(0.5 * dt * dt, vec_at(q, Q_A_D), vec_at(q, Q_X_D)))
            vd = axpy(dt, vec_at(q, Q_A_D), vec_at(q, Q_V_D))
            put_vec(q, Q_X_D, xd)
            put_vec(q, Q_V_D, vd)
    _store(s, x, v, R, om)
    s[S_ROTOR], s[S_ROTOR + 1], s[S_ROTOR + 2], s[S_ROTOR + 3] = r0, r1, r2, r3
    s[S_LANDED] = landed
    cmd[0], cmd[1], cmd[2], cmd[3] = u0, u1, u2, u3
    wr[0] = f
    wr[1], wr[2], wr[3] = M
    return clipped_any


@kernel_jit
def _vehicle_call(
    s: F64, q: F64, p: F64, dt: float, n_steps: int, ground: bool, alpha: float, cmd: F64, wr: F64, wind: F64,
    health: F64,
) -> bool:
    """Out-of-line entry to :func:`_vehicle` (numba's parfor analysis cannot see through the inlined tuples)."""
    return _vehicle(s, q, p, dt, n_steps, ground, alpha, cmd, wr, wind, health)


@kernel_jit
def _advance_serial(
    state: F64, sp: F64, p: F64, dt: float, n_steps: int, ground: bool, alpha: float, cmd: F64, wr: F64,
    sat: NDArray[np.bool_], wind: F64, health: F64,
) -> None:
    for b in range(state.shape[0]):
        sat[b] = _vehicle(state[b], sp[b], p, dt, n_steps, ground, alpha, cmd[b], wr[b], wind[b], health[b])


@parallel_jit
def _advance_parallel(
    state: F64, sp: F64, p: F64, dt: float, n_steps: int, ground: bool, alpha: float, cmd: F64, wr: F64,
    sat: NDArray[np.bool_], wind: F64, health: F64,
) -> None:
    for b in prange(state.shape[0]):
        sat[b] = _vehicle_call(state[b], sp[b], p, dt, n_steps, ground, alpha, cmd[b], wr[b], wind[b], health[b])


@kernel_jit
def _integrate_wrench(state: F64, wrench: F64, p: F64, dt: float, n_steps: int) -> None:
    for b in range(state.shape[0]):
        s = state[b]
        x, v, R, om = vec_at(s, S_X), vec_at(s, S_V), mat_at(s, S_R), vec_at(s, S_OMEGA)  # noqa: N806
        w = wrench[b]
        for _ in range(n_steps):
            x, v, R, om = rk4_step(  # noqa: N806
                p, x, v, R, om, w[0], (w[1], w[2], w[3]), dt, (0.0, 0.0, 0.0))
        _store(s, x, v, R, om)


def integrate_wrench(state: VehicleState, wrench: F64, airframe: Airframe | F64, dt: float, n_steps: int = 1
                     ) -> VehicleState:
    """The bare rigid body of eq. 11 under a held wrench (f, M1, M2, M3) per vehicle: no controller, no rotors, no
    ground. For checking the integrator against the physics (free fall, torque-free tumbling)."""
    p = airframe.packed() if isinstance(airframe, Airframe) else airframe
    out = state.copy()
    w = np.ascontiguousarray(np.broadcast_to(np.asarray(wrench, dtype=np.float64), (state.batch, 4)))
    _integrate_wrench(out.data, w, p, float(dt), int(n_steps))
    return out


_STILL: dict[int, F64] = {}
_HEALTHY: dict[int, F64] = {}


def _still_air(b: int) -> F64:
    """A shared (b, 3) zero wind (no allocation per call on the hot path; never written)."""
    w = _STILL.get(b)
    if w is None:
        w = _STILL[b] = np.zeros((b, 3))
    return w


def _all_healthy(b: int) -> F64:
    """A shared (b, 4) array of ones: every rotor healthy (multiplying by 1.0 is exact: the campaign path is
    unchanged bit for bit)."""
    h = _HEALTHY.get(b)
    if h is None:
        h = _HEALTHY[b] = np.ones((b, 4))
    return h


def motor_alpha(tau: float, dt: float) -> float:
    """Exact discrete gain of the first-order motor lag over one step (1 = no lag)."""
    return 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)


def advance_inplace(
    state: VehicleState,
    setpoint: Setpoint,
    airframe: Airframe | F64,
    dt: float,
    n_steps: int = 1,
    ground: bool = True,
    parallel: bool | None = None,
    rotor_cmd: F64 | None = None,
    wrench_cmd: F64 | None = None,
    saturated: NDArray[np.bool_] | None = None,
    wind: F64 | None = None,
    motor_health: F64 | None = None,
) -> None:
    """Like :func:`advance`, but updates ``state`` and ``setpoint`` in place (the hot path of the fleet loop).

    ``airframe`` may be pre-packed (``Airframe.packed()``) to skip re-packing on every call. ``wind`` (B, 3) NED m/s
    is the air velocity at each vehicle, held over the call (None: still air); it acts through the airframe's drag.
    ``motor_health`` (B, 4) scales each rotor's thrust command (0 = that motor failed off; None: all healthy).
    """
    p = airframe.packed() if isinstance(airframe, Airframe) else airframe
    b = state.batch
    if setpoint.batch != b:
        raise ValueError(f"state has {b} vehicles but setpoint has {setpoint.batch}")
    if not (dt > 0.0 and math.isfinite(dt)) or n_steps < 0:
        raise ValueError(f"bad step: dt={dt!r}, n_steps={n_steps!r}")
    cmd = np.empty((b, 4)) if rotor_cmd is None else rotor_cmd
    wr = np.empty((b, 4)) if wrench_cmd is None else wrench_cmd
    sat = np.empty(b, dtype=np.bool_) if saturated is None else saturated
    w = _still_air(b) if wind is None else np.ascontiguousarray(wind, dtype=np.float64)
    if w.shape != (b, 3):
        raise ValueError(f"wind must be ({b}, 3), got {w.shape}")
    h = _all_healthy(b) if motor_health is None else np.ascontiguousarray(motor_health, dtype=np.float64)
    if h.shape != (b, 4):
        raise ValueError(f"motor_health must be ({b}, 4), got {h.shape}")
    use_parallel = b >= PARALLEL_THRESHOLD if parallel is None else parallel
    kernel = _advance_parallel if use_parallel else _advance_serial
    kernel(state.data, setpoint.data, p, float(dt), int(n_steps), bool(ground), motor_alpha(float(p[P_TAU_MOTOR]), dt),
           cmd, wr, sat, w, h)


def warm_up() -> None:
    """Compile (or load from the on-disk cache) every kernel, so that the first real step is not a compile."""
    from flycam_sitl.core.airframe import LeeGains

    af = Airframe("warm-up", 1.0, ((0.01, 0.0, 0.0), (0.0, 0.01, 0.0), (0.0, 0.0, 0.02)), 0.2, 0.01, 10.0,
                  LeeGains(1.0, 1.0, 1.0, 1.0))
    st = VehicleState.create(np.zeros((1, 3)))
    sp = Setpoint.zeros(1)
    advance(st, sp, af, 0.002, 1, True, False)
    advance(st, sp, af, 0.002, 1, True, True)
    integrate_wrench(st, np.zeros(4), af, 0.002, 1)


def advance(
    state: VehicleState,
    setpoint: Setpoint,
    airframe: Airframe | F64,
    dt: float,
    n_steps: int = 1,
    ground: bool = True,
    parallel: bool | None = None,
    wind: F64 | None = None,
) -> StepResult:
    """Advance B vehicles by ``n_steps`` fixed steps of ``dt`` seconds with the setpoints held (and propagated).

    Pure: ``state`` and ``setpoint`` are not modified; the result holds new arrays.
    """
    new_state = state.copy()
    new_sp = setpoint.copy()
    b = state.batch
    cmd = np.empty((b, 4))
    wr = np.empty((b, 4))
    sat = np.empty(b, dtype=np.bool_)
    advance_inplace(new_state, new_sp, airframe, dt, n_steps, ground, parallel, cmd, wr, sat, wind)
    return StepResult(new_state, new_sp, cmd, sat, wr)

