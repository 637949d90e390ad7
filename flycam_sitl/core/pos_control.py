"""PX4's multicopter position-control envelope as a batched, state-carrying stage in front of the Lee controller.

Per vehicle and per frame (100 Hz in the fleet), after PX4's mc_pos_control (written independently):

    AUTO only:  target -> jerk-limited trajectory (core/trajectory.py; ArduPilot's command model core/ap_shaper.py
                when the command carries its jerks, ArduPilot's S-curve leg core/scurve.py when it carries a
                profile)                                                      -> pos_sp, vel_ff, acc_ff
    position:   vel_sp = vel_ff + P (pos_sp - x), horizontal |vel_sp| <= MPC_XY_VEL_MAX with the P part first,
                vertical in [-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN]
    velocity:   acc_sp = acc_ff + P_v (vel_sp - v) + integral - D_v dv/dt (low-passed at MPC_VELD_LP)
    thrust:     thrust axis from (acc_xy, g), tilt <= MPC_TILTMAX_AIR, collective from acc_z and MPC_THR_HOVER,
                vertical thrust in [MPC_THR_MIN, MPC_THR_MAX] keeping MPC_THR_XY_MARG for the horizontal,
                horizontal thrust within what is left, anti-windup of the integral
    output:     Lee POSITION setpoint x_d = x, v_d = v, a_d = the acceleration that thrust gives (propagated)

so the Lee controller only tracks the attitude and thrust PX4 would command, with its own position errors zero at
each frame. The vehicle's yaw (b1_d and derivatives) and every other field come from the caller's ``base``
setpoint; a vehicle whose command mode is OFF gets ``base`` unchanged (pass-through). Non-finite command fields
are ignored (the last valid value is kept, the vehicle's position on activation); a non-finite vehicle state gives
a hold at its last finite position. The caller keeps the :class:`EnvelopeMemory` (integrator, derivative filter,
last valid command, trajectory) between frames.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core import pos_params as pp
from flycam_sitl.core import setpoint as spm
from flycam_sitl.core import state as stm
from flycam_sitl.core._jit import inline_jit, kernel_jit
from flycam_sitl.core.ap_shaper import ap_shape_step
from flycam_sitl.core.pos_arrays import (
    C_AP_JERK_XY,
    C_AP_JERK_Z,
    C_MODE,
    C_SC,
    C_SC2,
    C_SPEED_DN,
    C_SPEED_UP,
    C_SPEED_XY,
    C_TKO_CEIL,
    C_TKO_RAMP,
    CA0,
    CF0,
    CP0,
    CPU0,
    CV0,
    CVU0,
    M_ACC,
    M_ACTIVE,
    M_HOLD,
    M_INT,
    M_POS,
    M_PREV_V,
    M_SC2_TIME,
    M_SC_SCALE,
    M_SC_TIME,
    M_TKO,
    M_TRAJ,
    M_VDOT,
    M_VEL,
    M_VEL_SP,
    EnvelopeCommand,
    EnvelopeMemory,
    EnvelopeMode,
)
from flycam_sitl.core.pos_params import PosControlParams
from flycam_sitl.core.scurve_reference import scurve_reference
from flycam_sitl.core.setpoint import Mode, Setpoint
from flycam_sitl.core.state import VehicleState
from flycam_sitl.core.trajectory import TRAJ_SIZE, smooth_step

__all__ = ["EnvelopeCommand", "EnvelopeMemory", "EnvelopeMode", "pos_control", "pos_control_inplace"]

F64 = NDArray[np.float64]
G = 9.81  # PX4's CONSTANTS_ONE_G rounded as the airframes' gravity


#: offsets of the other packed layouts, passed to the kernel at run time (robust to layout changes elsewhere)
_LAYOUT = np.array(
    [stm.SL_X.start, stm.SL_V.start, spm.MODE, spm.PROPAGATE, spm.X_D.start, spm.V_D.start, spm.A_D.start,
     spm.J_D.start, spm.S_D.start, int(Mode.POSITION)], dtype=np.int64,
)


@inline_jit
def _finite3(a: F64, i: int) -> bool:
    return math.isfinite(a[i]) and math.isfinite(a[i + 1]) and math.isfinite(a[i + 2])


@inline_jit
def _activate(m: F64, x: F64, v: F64, fresh: bool) -> None:
    """Enter a mode: hold here, AUTO reference from the current state; ``fresh`` also clears the loops' memory
    (integral, derivative), which a switch between two active modes keeps, as PX4's controller does."""
    if fresh:
        keep = (m[M_TKO], m[M_SC_TIME], m[M_SC_SCALE], m[M_SC2_TIME])  # the caller's, set with the command
        m[:] = 0.0
        m[M_TKO], m[M_SC_TIME], m[M_SC_SCALE], m[M_SC2_TIME] = keep
        m[M_PREV_V:M_PREV_V + 3] = v
    for i in range(3):
        m[M_POS + i], m[M_VEL + i], m[M_ACC + i] = x[i], 0.0, 0.0
        m[M_TRAJ + i], m[M_TRAJ + 3 + i], m[M_TRAJ + 6 + i], m[M_TRAJ + 9 + i] = x[i], v[i], 0.0, v[i]


@inline_jit
def _latch(m: F64, c: F64) -> None:
    """Keep each finite command component; a non-finite one leaves the last valid value."""
    for i in range(3):
        for src, dst in ((CP0, M_POS), (CV0, M_VEL), (CA0, M_ACC)):
            if math.isfinite(c[src + i]):
                m[dst + i] = c[src + i]


@inline_jit
def _speed(c: float, default: float) -> float:
    return c if (math.isfinite(c) and c > 0.0) else default


@inline_jit
def _takeoff_climb(c: F64, x: F64, target_z: float) -> bool:
    """A takeoff still climbing below its C_TKO_CEIL (MPC_LAND_ALT1 above the ground; PX4's FlightTaskAuto)."""
    ramp, ceil = c[C_TKO_RAMP], c[C_TKO_CEIL]
    return math.isfinite(ramp) and ramp > 0.0 and math.isfinite(ceil) and x[2] > ceil and target_z < x[2]


@inline_jit
def _auto_reference(m: F64, c: F64, p: F64, x: F64, v: F64, dt: float) -> None:
    """Advance the AUTO trajectory, slowed down while the vehicle lags behind it (PX4's time stretch).

    A takeoff below MPC_LAND_ALT1 (:func:`_takeoff_climb`) climbs as PX4's FlightTaskAuto has it there: vertical
    acceleration MPC_TKO_SPEED / MPC_TKO_RAMP_T (the motor ramp, at most MPC_ACC_UP_MAX) and the reference's altitude
    set to the vehicle's each frame, so the climb is the reference's velocity alone."""
    up = _speed(c[C_SPEED_UP], p[pp.P_Z_V_AUTO_UP])
    acc_up, acc_dn = p[pp.P_ACC_UP_MAX], p[pp.P_ACC_DOWN_MAX]
    tr = m[M_TRAJ:M_TRAJ + TRAJ_SIZE]
    target = (m[M_POS], m[M_POS + 1], m[M_POS + 2])
    if c[C_SC.start] > 0.0 or c[C_SC2.start] > 0.0:  # ArduPilot's S-curve legs (AC_WPNav)
        scurve_reference(m, c, p, x, v, dt)
        return
    jxy, jz = c[C_AP_JERK_XY], c[C_AP_JERK_Z]
    if jxy > 0.0 and jz > 0.0:  # ArduPilot's command model: no time stretch (AC_PosControl has none)
        ap_lim = (_speed(c[C_SPEED_XY], p[pp.P_XY_CRUISE]), up, _speed(c[C_SPEED_DN], p[pp.P_Z_V_AUTO_DN]),
                  p[pp.P_ACC_HOR], acc_up, acc_dn)  # fmt: skip
        ap_shape_step(tr, target, ap_lim, jxy, jz, dt)
        return
    if _takeoff_climb(c, x, target[2]):
        acc_up = acc_dn = min(acc_up, up / c[C_TKO_RAMP])
        tr[2] = x[2]
    lim = (_speed(c[C_SPEED_XY], p[pp.P_XY_CRUISE]), up, _speed(c[C_SPEED_DN], p[pp.P_Z_V_AUTO_DN]),
           p[pp.P_ACC_HOR], acc_up, acc_dn, p[pp.P_JERK_AUTO])  # fmt: skip
    stretch = 1.0
    vxy = math.hypot(tr[3], tr[4])
    if p[pp.P_XY_ERR_MAX] > 0.0 and vxy > 1e-3:  # horizontal lag of the vehicle behind the reference
        lag = ((tr[0] - x[0]) * tr[3] + (tr[1] - x[1]) * tr[4]) / vxy
        stretch = min(stretch, 1.0 - min(max(lag / p[pp.P_XY_ERR_MAX], 0.0), 1.0))
    if p[pp.P_Z_ERR_MAX] > 0.0 and abs(tr[5]) > 1e-3:
        lag = (tr[2] - x[2]) * (1.0 if tr[5] > 0.0 else -1.0)
        stretch = min(stretch, 1.0 - min(max(lag / p[pp.P_Z_ERR_MAX], 0.0), 1.0))
    if stretch > 0.0:
        smooth_step(tr, target, lim, dt * stretch)


@inline_jit
def _velocity_setpoint(p: F64, x: F64, sp: tuple[float, float, float], used: tuple[bool, bool, bool],
                       ff: tuple[float, float, float], up_max: float) -> tuple[float, float, float]:
    """Position P-loop plus feed-forward, horizontal norm limited with the P part first, vertical clamped (upward to
    ``up_max``, which a takeoff ramp may make negative: a downward push)."""
    px = p[pp.P_XY_P] * (sp[0] - x[0]) if used[0] else 0.0
    py = p[pp.P_XY_P] * (sp[1] - x[1]) if used[1] else 0.0
    pz = p[pp.P_Z_P] * (sp[2] - x[2]) if used[2] else 0.0
    vmax = p[pp.P_XY_VEL_MAX]
    sx, sy = px + ff[0], py + ff[1]
    if sx * sx + sy * sy > vmax * vmax:
        npos = math.hypot(px, py)
        if npos >= vmax:
            sx, sy = px * vmax / npos, py * vmax / npos
        else:  # the largest share s of the feed-forward with |P + s ff| = vmax
            a = ff[0] * ff[0] + ff[1] * ff[1]
            b = px * ff[0] + py * ff[1]
            s = (-b + math.sqrt(b * b + a * (vmax * vmax - npos * npos))) / a
            sx, sy = px + s * ff[0], py + s * ff[1]
    sz = min(max(pz + ff[2], -up_max), p[pp.P_Z_VEL_MAX_DN])
    return sx, sy, sz


@inline_jit
def _takeoff_up_limit(m: F64, c: F64, p: F64, dt: float) -> float:
    """PX4's takeoff ramp (mc_pos_control Takeoff): the upward velocity limit starts at -g / MPC_Z_VEL_P_ACC (the
    vehicle pressed onto the ground while spooling up: progress < 0) and rises linearly to the takeoff climb speed
    over C_TKO_RAMP seconds; without a takeoff, MPC_Z_VEL_MAX_UP."""
    up: float = p[pp.P_Z_VEL_MAX_UP]
    ramp = c[C_TKO_RAMP]
    if not (math.isfinite(ramp) and ramp > 0.0) or m[M_TKO] >= 1.0:
        return up
    m[M_TKO] = min(m[M_TKO] + dt / ramp, 1.0)
    climb = min(_speed(c[C_SPEED_UP], p[pp.P_Z_V_AUTO_UP]), up)
    start = -G / max(p[pp.P_Z_VEL_P], 0.01)
    progress = max(m[M_TKO], 0.0)
    return min(start + progress * (climb - start), up)


@inline_jit
def _thrust(p: F64, a: tuple[float, float, float]) -> tuple[float, float, float]:
    """Normalised thrust vector (NED, up = -z) for acceleration a: tilt-limited axis from (a_xy, g)."""
    hover = p[pp.P_THR_HOVER]
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + G * G)
    bx, by, bz = -a[0] / n, -a[1] / n, G / n  # body z axis (down)
    cmax = math.cos(math.radians(p[pp.P_TILTMAX]))
    if bz < cmax:
        h = math.hypot(bx, by)
        k = math.sqrt(1.0 - cmax * cmax) / h
        bx, by, bz = bx * k, by * k, cmax
    coll = min((a[2] * hover / G - hover) / bz, -p[pp.P_THR_MIN])
    return bx * coll, by * coll, bz * coll


@inline_jit
def _velocity_control(p: F64, m: F64, v: F64, vsp: tuple[float, float, float], acc_ff: F64, dt: float,
                      free_xy: bool) -> tuple[float, float, float]:
    """PID on velocity -> thrust with PX4's saturations and anti-windup; returns the acceleration produced.
    ``free_xy``: no horizontal velocity loop (error, integral and derivative zero), the feed-forward alone."""
    ex, ey, ez = vsp[0] - v[0], vsp[1] - v[1], vsp[2] - v[2]
    kp, ki, kd = p[pp.P_XY_VEL_P], p[pp.P_XY_VEL_I], p[pp.P_XY_VEL_D]
    if free_xy:
        ex = ey = kd = 0.0
        m[M_INT] = m[M_INT + 1] = 0.0
    ax = acc_ff[0] + kp * ex + m[M_INT] - kd * m[M_VDOT]
    ay = acc_ff[1] + kp * ey + m[M_INT + 1] - kd * m[M_VDOT + 1]
    az = acc_ff[2] + p[pp.P_Z_VEL_P] * ez + m[M_INT + 2] - p[pp.P_Z_VEL_D] * m[M_VDOT + 2]
    tx, ty, tz = _thrust(p, (ax, ay, az))
    tmin, tmax = p[pp.P_THR_MIN], p[pp.P_THR_MAX]
    if (tz >= -tmin and ez >= 0.0) or (tz <= -tmax and ez <= 0.0):
        ez = 0.0  # vertical anti-windup
    txy = math.hypot(tx, ty)
    margin = min(txy, p[pp.P_THR_XY_MARG])
    tz = min(max(tz, -math.sqrt(tmax * tmax - margin * margin)), -tmin)
    rest = tmax * tmax - tz * tz
    txy_max = math.sqrt(rest) if rest > 0.0 else 0.0
    if txy > txy_max:
        tx, ty = tx * txy_max / txy, ty * txy_max / txy
    scale = G / p[pp.P_THR_HOVER]
    px, py = tx * scale, ty * scale  # horizontal acceleration produced
    if ax * ax + ay * ay > px * px + py * py:  # tracking anti-windup while saturated
        arw = 2.0 / kp
        ex -= arw * (ax - px)
        ey -= arw * (ay - py)
    if not free_xy:
        m[M_INT] += ki * ex * dt
        m[M_INT + 1] += ki * ey * dt
    m[M_INT + 2] += p[pp.P_Z_VEL_I] * ez * dt
    return px, py, tz * scale + G


@inline_jit
def _vehicle(s: F64, c: F64, p: F64, m: F64, base: F64, out: F64, lay: NDArray[np.int64], dt: float) -> None:
    out[:] = base
    mode = int(c[C_MODE]) if math.isfinite(c[C_MODE]) else -1
    if mode != EnvelopeMode.OFFBOARD and mode != EnvelopeMode.AUTO:
        mode = int(m[M_ACTIVE]) if mode == -1 else 0  # non-finite mode: keep the last one
        if mode == 0:
            m[M_ACTIVE] = 0.0
            return
    x, v = s[lay[0]:lay[0] + 3], s[lay[1]:lay[1] + 3]
    out[lay[2]], out[lay[3]] = lay[9], 1.0
    out[lay[7]:lay[7] + 3] = 0.0
    out[lay[8]:lay[8] + 3] = 0.0
    if not (_finite3(x, 0) and _finite3(v, 0)):
        out[lay[4]:lay[4] + 3] = m[M_HOLD:M_HOLD + 3]  # zeros if never active
        out[lay[5]:lay[5] + 3] = 0.0
        out[lay[6]:lay[6] + 3] = 0.0
        return
    if m[M_ACTIVE] != mode:
        _activate(m, x, v, m[M_ACTIVE] == 0.0)
    _latch(m, c)
    if mode == EnvelopeMode.AUTO:
        _auto_reference(m, c, p, x, v, dt)
        sp = (m[M_TRAJ], m[M_TRAJ + 1], m[M_TRAJ + 2])
        used = (True, True, True)
        ff = (m[M_TRAJ + 3], m[M_TRAJ + 4], m[M_TRAJ + 5])
        acc_ff = m[M_TRAJ + 6:M_TRAJ + 9]
    else:
        sp = (m[M_POS], m[M_POS + 1], m[M_POS + 2])
        used = (c[CPU0] > 0.5, c[CPU0 + 1] > 0.5, c[CPU0 + 2] > 0.5)
        ff = (m[M_VEL] if c[CVU0] > 0.5 else 0.0, m[M_VEL + 1] if c[CVU0 + 1] > 0.5 else 0.0,
              m[M_VEL + 2] if c[CVU0 + 2] > 0.5 else 0.0)
        acc_ff = m[M_ACC:M_ACC + 3]
    lp = p[pp.P_VELD_LP]
    k = 1.0 if lp <= 0.0 else dt / (dt + 1.0 / (2.0 * math.pi * lp))
    for i in range(3):
        m[M_VDOT + i] += k * ((v[i] - m[M_PREV_V + i]) / dt - m[M_VDOT + i])
        m[M_PREV_V + i] = v[i]
    up_max = _takeoff_up_limit(m, c, p, dt) if mode == EnvelopeMode.AUTO else p[pp.P_Z_VEL_MAX_UP]
    vsp = _velocity_setpoint(p, x, sp, used, ff, up_max)
    m[M_VEL_SP], m[M_VEL_SP + 1], m[M_VEL_SP + 2] = vsp
    free_xy = mode == EnvelopeMode.OFFBOARD and c[CF0] > 0.5 and c[CF0 + 1] > 0.5
    a = _velocity_control(p, m, v, vsp, acc_ff, dt, free_xy)
    out[lay[4]:lay[4] + 3] = x
    out[lay[5]:lay[5] + 3] = v
    out[lay[6]], out[lay[6] + 1], out[lay[6] + 2] = a
    if not (_finite3(out, lay[6]) and _finite3(m, M_INT)):  # e.g. unchecked packed parameters: hold here
        _activate(m, x, v, True)
        out[lay[5]:lay[5] + 3] = 0.0
        out[lay[6]:lay[6] + 3] = 0.0
    m[M_HOLD:M_HOLD + 3] = x
    m[M_ACTIVE] = mode


@kernel_jit
def _run(state: F64, cmd: F64, prm: F64, mem: F64, base: F64, out: F64, lay: NDArray[np.int64], dt: float) -> None:
    for b in range(state.shape[0]):
        _vehicle(state[b], cmd[b], prm[b], mem[b], base[b], out[b], lay, dt)


def pos_control_inplace(vehicle: VehicleState, command: EnvelopeCommand, base: Setpoint,
                        params: PosControlParams | F64, memory: EnvelopeMemory, dt: float, out: Setpoint) -> None:
    """One frame of the envelope for B vehicles: writes ``out`` and updates ``memory`` (the fleet's hot path).

    ``params`` may be pre-packed (``PosControlParams.packed()``, (B, N_PARAMS)). ``out`` may be ``base`` itself
    (the fleet's own setpoint array): OFF rows are then left as they are, so they keep being propagated by
    ``advance_inplace`` exactly as without the envelope, and active rows are rewritten every frame. With that
    aliasing the caller must write a fresh row (hold, idle, ...) when it turns a vehicle OFF, since the row last
    written by the envelope is a moving reference (x_d, v_d, a_d propagated).
    """
    p = params.packed() if isinstance(params, PosControlParams) else params
    b = vehicle.batch
    if not (command.batch == base.batch == memory.batch == out.batch == p.shape[0] == b):
        raise ValueError("vehicle, command, base, params, memory and out must have the same batch size")
    if p.shape[1] != pp.N_PARAMS:
        raise ValueError(f"packed params must be (B, {pp.N_PARAMS}), got {p.shape}")
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"bad frame step dt={dt!r}")
    _run(vehicle.data, command.data, p, memory.data, base.data, out.data, _LAYOUT, float(dt))


def pos_control(vehicle: VehicleState, command: EnvelopeCommand, base: Setpoint, params: PosControlParams | F64,
                memory: EnvelopeMemory, dt: float) -> tuple[Setpoint, EnvelopeMemory]:
    """Pure form of :func:`pos_control_inplace`: returns the Lee setpoint and the new memory."""
    out = Setpoint.zeros(vehicle.batch)
    mem = memory.copy()
    pos_control_inplace(vehicle, command, base, params, mem, dt, out)
    return out, mem
