"""The formation law of Sec. III (eq. 1-10) as a pure batched function: what each camera asks its autopilot for.

Inputs are exactly what an agent has: its own state (x_i, v_i, attitude R_i), the relative vectors (and relative
velocities) of the neighbours it senses within rho, the target's state (pose, velocity, acceleration, heading rates)
and the time since initialisation. The law keeps no memory. Output: a POSITION setpoint (x_d, v_d, a_d, j_d, b1_d and
its derivatives) per camera that the Lee controller tracks with ``propagate = 1`` (the reference is extrapolated
with v_d, a_d between the 1/dk updates).

Shapes: (B, N, ...) — B independent teams (runs) of N cameras. A single agent is B = 1, N = 1 with its M
neighbours; the campaign is B = runs, N = cameras, M = N (the diagonal masked).

The law (docs/science.md sections 2-6 explain each departure from the printed equations):

- goals (eq. 6): ``g_i = x_t + R_t x_f,i`` with its exact velocity, acceleration and jerk from the target state
  (the formation turns with the target; omega_t = yaw rate about the down axis); the rotational part of the
  feed-forward fades in near the slot (``ff_radius``);
- eq. 7, world-frame reading, saturated: ``v_l = sat_vmax(k_p (g_i - x_i))``;
- eq. 8: ``beta = clip((t - t0) / tau, 0, 1)`` scales every goal-related term (attraction and goal feed-forward);
- eq. 1-5: ``F_m = beta F_g + F_r`` (forces.goal_force, forces.neighbour_force);
- eq. 9 as a velocity command: ``v_d = y beta (v_ff + v_l + (dk/m) F_g) + v_rep``,
  ``v_rep = cap((dk/m) F_r + v_brake)`` with ``v_brake`` the closing-speed limit (forces.braking_velocity: a
  closing pair must be able to stop ``brake_distance`` apart), ``y = 1 - |v_rep| / yield_speed`` (every goal term
  yields to collision avoidance), ``a_d = y beta a_ff``,
  ``x_d = x_i`` (blending into g_i within ``track_radius``): propagated over one step the reference reaches
  ``x_i + v_d dk + a_d dk^2 / 2`` — eq. 9's next desired location, with the goal's motion fed forward;
- eq. 10: the desired heading psi* is the direction of the horizontal part of that step's displacement
  ``x_d(k+1) - x_i``, blended with a small ``heading_blend`` speed along the target heading so it is defined at
  rest; ``b1_d`` slews towards psi* from the current heading at a bounded yaw rate (with b1_d_dot, b1_d_ddot
  feed-forward), because the Lee 2010 airframe's yaw authority (c_tau = 8e-4 m) cannot follow heading steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core.forces import braking_velocity, dot3, goal_force, neighbour_force
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.target import TargetState

F64 = NDArray[np.float64]
B8 = NDArray[np.bool_]


@dataclass(frozen=True)
class FormationParams:
    """Constants of the law. a, b, c, rho, tau, dk are the paper's; the rest stand in for the unpublished ones of
    ref. [16] (docs/science.md, "Constants", gives the reasoning)."""

    dk: float = 0.04  # s, update period of the law
    tau: float = 3.0  # s, eq. 8 deadline (ramp duration from initialisation)
    rho: float = 8.0  # m, neighbour sensing range
    a: float = 4.0  # eq. 4
    b: float = 1.0  # eq. 4
    c: float = 0.6  # eq. 4
    mass: float = 4.34  # kg, m_i of eq. 9 (the Lee 2010 quadrotor)
    k_p: float = 1.0  # 1/s, eq. 7 gain (the paper's implicit unit gain)
    v_max: float = 3.0  # m/s, saturation of eq. 7's approach speed relative to the goal
    k_g: float = 54.25  # N, eq. 2 attraction: (dk/m) K_g = 0.5 m/s far from the goal
    l_g: float = 1.0  # m, radius inside which eq. 2 is linear
    d_g: float = 27.125  # N s/m, eq. 2 damping: (dk/m) D_g = 0.25
    k_d: float = 2000.0  # N/m, eq. 5 spring
    d_d: float = 8000.0  # N s/m, eq. 5 damper (closing speed)
    l_r: float = 2.8  # m, eq. 5 inter-distance below which neighbours repel
    v_rep_max: float = 10.0  # m/s, cap of the neighbour velocity term
    heading_blend: float = 0.3  # m/s, target-heading bias of eq. 10 (keeps b1_d defined at rest)
    ff_radius: float = 1.5  # m, the goal's rotational feed-forward fades out between 1x and 2x this goal distance
    track_radius: float = 0.25  # m, the reference becomes the goal itself between 2x and 1x this goal distance
    yield_speed: float = 6.0  # m/s, goal terms scaled by 1 - |v_rep| / yield_speed (collision avoidance first)
    brake_distance: float = 2.5  # m, closing-speed limit: centre distance at which a closing pair must have stopped
    brake_decel: float = 6.0  # m/s^2, relative deceleration of a pair the limit assumes (3 m/s^2 per camera)
    brake_lag: float = 0.3  # s, reaction lag the limit assumes (the autopilot's velocity loop)
    yaw_gain: float = 0.8  # 1/s, heading error -> yaw-rate command
    yaw_rate_max: float = 0.4  # rad/s, cap of the yaw-rate command (the airframe's yaw authority is small)

    def validate(self) -> list[str]:
        problems = []
        for f in fields(self):
            val = getattr(self, f.name)
            if not math.isfinite(val):
                problems.append(f"{f.name}: must be finite, got {val!r}")
            elif f.name in ("b", "d_g", "d_d", "heading_blend", "brake_distance", "brake_lag"):
                if val < 0.0:
                    problems.append(f"{f.name}: must be >= 0, got {val!r}")
            elif val <= 0.0:
                problems.append(f"{f.name}: must be > 0, got {val!r}")
        return problems


@dataclass(frozen=True)
class Goals:
    """Goal positions g_i and their first three time derivatives, (B, N, 3) each; ``v_t``, ``a_t``, ``j_t``
    (B, 1, 3) the target's own (translational) part of them."""

    g: F64
    v: F64
    a: F64
    v_t: F64
    a_t: F64
    j: F64
    j_t: F64


@dataclass(frozen=True)
class Neighbours:
    """What each camera senses of its neighbours: ``rel_pos[b, i, j] = L_ij = x_j - x_i`` (m), ``rel_vel`` its rate,
    ``valid`` (B, N, M) True for neighbours that are sensed (within rho, alive)."""

    rel_pos: F64  # (B, N, M, 3)
    rel_vel: F64  # (B, N, M, 3)
    valid: B8  # (B, N, M)

    @classmethod
    def from_states(cls, x: F64, v: F64, rho: float, pos_noise: F64 | None = None) -> Neighbours:
        """All-pairs sensing inside each team of (B, N, 3) positions/velocities (campaign, tests).

        ``pos_noise`` (B, N, N, 3) is added to the measured relative vectors; the range limit applies to the
        measured distance; a camera never senses itself.
        """
        rel_pos = x[:, None, :, :] - x[:, :, None, :]
        rel_vel = v[:, None, :, :] - v[:, :, None, :]
        if pos_noise is not None:
            rel_pos = rel_pos + pos_noise
        d2 = dot3(rel_pos, rel_pos)
        n = x.shape[1]
        valid = (d2 <= rho * rho) & ~np.eye(n, dtype=bool)[None, :, :]
        return cls(rel_pos, rel_vel, valid)

    @classmethod
    def none(cls, batch: int, cameras: int) -> Neighbours:
        empty = np.zeros((batch, cameras, 0, 3))
        return cls(empty, empty.copy(), np.zeros((batch, cameras, 0), bool))


@dataclass(frozen=True)
class FormationCommand:
    """The law's output per camera (B, N, 3), world NED; ``beta`` (B,)."""

    x_d: F64
    v_d: F64
    a_d: F64
    j_d: F64  # goal jerk feed-forward (the Lee controller's attitude feed-forward; MAVLink setpoints have none)
    b1_d: F64
    b1_d_dot: F64
    b1_d_ddot: F64
    beta: F64
    v_goal: F64  # goal-related part of v_d (diagnostics)
    v_rep: F64  # neighbour part of v_d (diagnostics)
    heading: F64  # (B, N) eq. 10 desired heading psi* (rad) that b1_d slews towards

    def setpoint(self) -> Setpoint:
        """POSITION setpoints with propagation, one row per camera in (B, N) row-major order."""
        sp = Setpoint.position(
            self.x_d.reshape(-1, 3), self.v_d.reshape(-1, 3), self.a_d.reshape(-1, 3), self.b1_d.reshape(-1, 3),
            propagate=True,
        )
        sp.j_d[:] = self.j_d.reshape(-1, 3)
        sp.b1_d_dot[:] = self.b1_d_dot.reshape(-1, 3)
        sp.b1_d_ddot[:] = self.b1_d_ddot.reshape(-1, 3)
        return sp


def goal_kinematics(target: TargetState, offsets: F64) -> Goals:
    """Eq. 6: goals ``x_t + R_t x_f`` and their exact derivatives for a (B,)-batched target.

    ``offsets`` (N, 3) or (B, N, 3): formation slots x_f in the target frame (NED, z = -H).
    """
    b = target.x.shape[0]
    off = np.broadcast_to(np.asarray(offsets, dtype=np.float64), (b, *np.shape(offsets)[-2:]))
    c, s = np.cos(target.yaw)[:, None], np.sin(target.yaw)[:, None]
    dx = c * off[..., 0] - s * off[..., 1]  # d = R_t x_f (yaw-only R_t)
    dy = s * off[..., 0] + c * off[..., 1]
    dz = off[..., 2]
    r = target.yaw_rate[:, None]
    ra = target.yaw_acc[:, None]
    g = target.x[:, None, :] + np.stack([dx, dy, dz], axis=-1)
    # omega = (0, 0, r): omega x d = r (-dy, dx, 0); omega x (omega x d) = -r^2 (dx, dy, 0)
    vg = target.v[:, None, :] + np.stack([-r * dy, r * dx, np.zeros_like(dz)], axis=-1)
    ag = target.a[:, None, :] + np.stack([-ra * dy - r * r * dx, ra * dx - r * r * dy, np.zeros_like(dz)], axis=-1)
    # jerk: (r'' - r^3) (e3 x d) - 3 r r' d_h
    jt = np.zeros_like(target.a) if target.j is None else target.j
    rj = np.zeros_like(r) if target.yaw_jerk is None else target.yaw_jerk[:, None]
    cj = rj - r * r * r
    jg = jt[:, None, :] + np.stack([-cj * dy - 3.0 * r * ra * dx, cj * dx - 3.0 * r * ra * dy, np.zeros_like(dz)],
                                   axis=-1)
    return Goals(g, vg, ag, target.v[:, None, :].copy(), target.a[:, None, :].copy(), jg, jt[:, None, :].copy())


def goal_kinematics_one(target: TargetState, offset: F64) -> tuple[Goals, F64]:
    """:func:`goal_kinematics` and ``target.heading`` of ONE target state (T = 1) and ONE slot (``offset`` (1, 3)),
    element for element the same operations on floats (an agent's law step: tens of numpy calls on 3-vectors cost
    more than the law's arithmetic); (goals (1, 1, 3) each, heading (1, 3))."""
    cos, sin = np.cos(target.yaw), np.sin(target.yaw)  # the batched call's ufuncs: bit for bit its values
    c, s = float(cos[0]), float(sin[0])
    o0, o1, o2 = (float(u) for u in np.asarray(offset, dtype=np.float64).reshape(3))
    x0, x1, x2 = (float(u) for u in target.x[0])
    v0, v1, v2 = (float(u) for u in target.v[0])
    a0, a1, a2 = (float(u) for u in target.a[0])
    r, ra = float(target.yaw_rate[0]), float(target.yaw_acc[0])
    dx, dy, dz = c * o0 - s * o1, s * o0 + c * o1, o2
    j0, j1, j2 = (0.0, 0.0, 0.0) if target.j is None else (float(u) for u in target.j[0])
    cj = (0.0 if target.yaw_jerk is None else float(target.yaw_jerk[0])) - r * r * r
    g = np.array([[[x0 + dx, x1 + dy, x2 + dz]]])
    vg = np.array([[[v0 + -r * dy, v1 + r * dx, v2 + 0.0]]])
    ag = np.array([[[a0 + (-ra * dy - r * r * dx), a1 + (ra * dx - r * r * dy), a2 + 0.0]]])
    jg = np.array([[[j0 + (-cj * dy - 3.0 * r * ra * dx), j1 + (cj * dx - 3.0 * r * ra * dy), j2 + 0.0]]])
    goals = Goals(g, vg, ag, np.array([[[v0, v1, v2]]]), np.array([[[a0, a1, a2]]]), jg, np.array([[[j0, j1, j2]]]))
    return goals, np.array([[c, s, 0.0]])


def beta_ramp(t: F64 | float, t0: F64 | float, tau: float) -> F64:
    """Eq. 8: 0 at initialisation t0, rising linearly to 1 at t0 + tau, then 1."""
    out: F64 = np.clip((np.asarray(t, dtype=np.float64) - t0) / tau, 0.0, 1.0)
    return out


def _cap(u: F64, limit: float) -> F64:
    n = np.sqrt(dot3(u, u))[..., None]
    out: F64 = u * np.minimum(1.0, limit / np.maximum(n, 1e-300))
    return out


def _heading_command(
    v_d: F64, a_d: F64, R: F64, target_heading: F64, p: FormationParams  # noqa: N803
) -> tuple[F64, F64, F64, F64]:
    """Eq. 10 for (B, N) cameras: b1_d and its two derivatives, and the heading psi* they steer towards."""
    # eq. 10: heading along the displacement of this step, plus a small bias along the target's heading
    disp = v_d * p.dk + (0.5 * p.dk * p.dk) * a_d
    hb = np.broadcast_to(target_heading[:, None, :], v_d.shape)
    h = disp + (p.heading_blend * p.dk) * hb
    h = np.stack([h[..., 0], h[..., 1], np.zeros_like(h[..., 0])], axis=-1)
    hn = np.sqrt(h[..., 0] * h[..., 0] + h[..., 1] * h[..., 1])
    ok = hn > 1e-9
    psi_star = np.where(ok, np.arctan2(h[..., 1], h[..., 0]), np.arctan2(hb[..., 1], hb[..., 0]))
    # the heading is reached through a bounded yaw-rate command from the current heading (anchored to the actual
    # attitude like x_d = x_i), so the autopilot's yaw loop is never asked for more than its small yaw authority
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    err = np.mod(psi_star - psi + math.pi, 2.0 * math.pi) - math.pi
    r_d = np.clip(p.yaw_gain * err, -p.yaw_rate_max, p.yaw_rate_max)
    psi_d = psi + r_d * p.dk
    c, s = np.cos(psi_d), np.sin(psi_d)
    z = np.zeros_like(c)
    b1 = np.stack([c, s, z], axis=-1)
    b1_dot = np.stack([-r_d * s, r_d * c, z], axis=-1)
    b1_ddot = np.stack([-r_d * r_d * c, -r_d * r_d * s, z], axis=-1)
    return b1, b1_dot, b1_ddot, psi_star


def formation_command(
    t: F64 | float,
    x: F64,
    v: F64,
    R: F64,  # noqa: N803
    goals: Goals,
    neighbours: Neighbours,
    target_heading: F64,
    params: FormationParams,
    t0: F64 | float = 0.0,
) -> FormationCommand:
    """One update of the law for B teams of N cameras.

    ``t``, ``t0``: scalars or (B,) times (s) — now and the initialisation time of eq. 8. ``x``, ``v`` (B, N, 3):
    own position and velocity; ``R`` (B, N, 3, 3) own attitude (its heading anchors the heading command).
    ``target_heading`` (B, 3): the target's first axis R_t e1.
    """
    p = params
    b = x.shape[0]
    beta = np.broadcast_to(beta_ramp(t, t0, p.tau), (b,)).astype(np.float64)
    bb = beta[:, None, None]
    e = goals.g - x
    # goal feed-forward: the target's motion always, the formation's rotation (omega_t x R_t x_f) only near the slot
    en = np.sqrt(dot3(e, e))[..., None]
    s_ff = np.clip(2.0 - en / p.ff_radius, 0.0, 1.0)
    v_ff = goals.v_t + s_ff * (goals.v - goals.v_t)
    a_ff = goals.a_t + s_ff * (goals.a - goals.a_t)
    j_ff = goals.j_t + s_ff * (goals.j - goals.j_t)
    v_l = _cap(p.k_p * e, p.v_max)  # eq. 7 (world frame), saturated
    f_g = goal_force(e, v_ff - v, p.k_g, p.l_g, p.d_g)  # eq. 2, dL/dk = (fed-forward) goal velocity - own
    f_r = neighbour_force(neighbours.rel_pos, neighbours.rel_vel, neighbours.valid, p.a, p.b, p.c, p.k_d, p.d_d, p.l_r)
    gain = p.dk / p.mass
    v_goal = bb * (v_ff + v_l + gain * f_g)
    # closing-speed limit (time to contact), on top of eq. 5's distance-weighted damper
    v_brk = braking_velocity(neighbours.rel_pos, neighbours.rel_vel, neighbours.valid, p.brake_distance,
                             p.brake_decel, p.brake_lag)
    v_rep = _cap(gain * f_r + v_brk, p.v_rep_max)
    # collision avoidance has priority: every goal term (velocity, acceleration and jerk feed-forward, the position
    # blend near the slot) yields to the neighbour term
    yield_f = np.clip(1.0 - np.sqrt(dot3(v_rep, v_rep))[..., None] / p.yield_speed, 0.0, 1.0)
    by = yield_f * bb
    v_goal = yield_f * v_goal
    v_d = v_goal + v_rep  # eq. 9 as a velocity
    a_d = by * a_ff
    b1, b1_dot, b1_ddot, psi_star = _heading_command(v_d, a_d, R, target_heading, p)
    # near the slot the reference is the goal itself (the Lee controller's own position loop tracks it), far from
    # it the reference starts at the camera (x_d = x_i, eq. 9) and only v_d, a_d steer
    s_x = np.clip(2.0 - en / p.track_radius, 0.0, 1.0)
    x_d = x + (by * s_x) * e
    return FormationCommand(x_d, v_d, a_d, by * j_ff, b1, b1_dot, b1_ddot, beta, v_goal, v_rep, psi_star)


def table_one_offsets(cameras: int, radius: float, altitude: float) -> F64:
    """Table I slots ``x_f,i = (L cos((i-1) pi/(N/2)), L sin((i-1) pi/(N/2)), H)`` in NED (z = -H), (N, 3).

    Slot 1 is straight ahead of the target (along its heading), slots go clockwise seen from above (NED yaw).
    """
    ang = np.arange(cameras, dtype=np.float64) * (2.0 * math.pi / cameras)
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(cameras, -altitude)], axis=-1)
