"""The campaign engine: all runs of a chunk of one mission as ONE batch of runs x cameras vehicles.

Per law update (every dk) the whole batch goes through exactly the code the agents and the SITL fleet use:
``core.formation`` (the law, batched over runs and cameras), one ``core.sim.advance_inplace`` call (Lee controller,
mixer, rigid body at the mission's physics rate, n = physics_rate * dk steps with the setpoint propagated),
``core.target`` (the target) and ``core.camera`` (the view metric). Nothing here re-implements any of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.apps.campaign.initial import STREAM_NOISE, initial_poses, run_rng
from flycam_sitl.core.airframe import Airframe
from flycam_sitl.core.camera import camera_axes_body, vertices_in_view
from flycam_sitl.core.forces import dot3
from flycam_sitl.core.formation import Goals, Neighbours, formation_command, goal_kinematics
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.sim import advance_inplace
from flycam_sitl.core.state import VehicleState
from flycam_sitl.core.target import TargetState, target_state, target_vertices

F64 = NDArray[np.float64]


@dataclass
class ChunkResult:
    """Per-run arrays of ``count`` runs starting at ``run_start`` (R = count, K = steps, N = cameras)."""

    mission: str
    run_start: int
    dist: NDArray[np.float32]  # (R, K+1, N) distance to goal |x_i - g_i| (m) at t = k dk
    views: NDArray[np.uint8]  # (R, K+1, N) target vertices in view
    min_sep: NDArray[np.float32]  # (R, K+1) smallest camera-camera distance (m)
    settle_s: F64  # (R, N) time from which |x - g| < epsilon until the end (NaN: never)
    converge_s: F64  # (R, N) same for the looser tolerance converge_m
    collisions: NDArray[np.int64]  # (R,) camera pairs that came closer than collision_distance_m
    final_err: F64  # (R, N) |x - g| at the end (m)
    saturated_frac: F64  # (R, N) fraction of law steps in which a rotor command was clipped
    x: F64 | None = None  # (R, K+1, N, 3) positions (only with record_positions)
    att: F64 | None = None  # (R, K+1, N, 3, 3) attitudes (only with record_positions; not stored in chunks)

    @property
    def runs(self) -> int:
        return int(self.dist.shape[0])

    def arrays(self) -> dict[str, NDArray[np.generic]]:
        out: dict[str, NDArray[np.generic]] = {
            "run_index": np.arange(self.run_start, self.run_start + self.runs, dtype=np.int64),
            "dist": self.dist, "views": self.views, "min_sep": self.min_sep, "settle_s": self.settle_s,
            "converge_s": self.converge_s, "collisions": self.collisions, "final_err": self.final_err,
            "saturated_frac": self.saturated_frac,
        }
        if self.x is not None:
            out["x"] = self.x
        return out


def settle_times(dist: F64, tol: float, dk: float) -> F64:
    """(R, K+1, N) distances -> (R, N) first time from which every later sample is < tol (NaN if the last is not)."""
    bad = dist >= tol
    k1 = dist.shape[1]
    # index of the last bad sample + 1 (0 if never bad)
    last_bad = np.where(bad.any(axis=1), k1 - np.argmax(bad[:, ::-1, :], axis=1), 0)
    out: F64 = np.where(bad[:, -1, :], np.nan, last_bad * dk)
    return out


def team_goals(mission: Mission, target: TargetState) -> Goals:
    """Goals of the mission's slots for a (T,)-batched target: (T, N, 3)."""
    return goal_kinematics(target, mission.formation.offsets())


def initial_state(mission: Mission, airframe: Airframe, seed: int, run_start: int, count: int) -> VehicleState:
    xs, yaws = zip(*(initial_poses(mission, seed, r) for r in range(run_start, run_start + count)), strict=True)
    x0 = np.concatenate(xs, axis=0)
    yaw = np.concatenate(yaws, axis=0)
    return VehicleState.hovering(x0, airframe.mass, airframe.gravity, yaw)


def simulate(
    mission: Mission,
    seed: int | None = None,
    run_start: int = 0,
    count: int = 1,
    airframe: Airframe | None = None,
    record_positions: bool = False,
    parallel: bool | None = False,
) -> ChunkResult:
    """Fly runs ``run_start .. run_start + count - 1`` of ``mission`` as one batch and measure them."""
    seed = mission.seed if seed is None else seed
    af = load_airframe(mission.airframe_path) if airframe is None else airframe
    packed = af.packed()
    n = mission.formation.cameras
    r = count
    k_steps = mission.steps
    dk = mission.dk
    law = mission.law
    size = mission.target.size
    offsets = mission.formation.offsets()
    axes = camera_axes_body(offsets, size)

    t_all = np.arange(k_steps + 1, dtype=np.float64) * dk
    tgt = target_state(mission.target, t_all)
    goals_all = team_goals(mission, tgt)  # (T, N, 3): the same for every run
    verts_all = target_vertices(tgt, size)  # (T, 8, 3)
    heading_all = tgt.heading  # (T, 3)

    state = initial_state(mission, af, seed, run_start, r)
    sp = Setpoint.zeros(r * n)
    cmd_buf = np.empty((r * n, 4))
    wr_buf = np.empty((r * n, 4))
    sat_buf = np.empty(r * n, dtype=np.bool_)
    sat_count = np.zeros((r, n))
    noise_sd = mission.sensing.range_noise_m
    noise_rngs = [run_rng(seed, mission, run, STREAM_NOISE) for run in range(run_start, run_start + r)]

    dist = np.empty((r, k_steps + 1, n))
    views = np.empty((r, k_steps + 1, n), dtype=np.uint8)
    min_sep = np.empty((r, k_steps + 1))
    close = np.zeros((r, n, n), dtype=bool)
    xs = np.empty((r, k_steps + 1, n, 3)) if record_positions else None
    atts = np.empty((r, k_steps + 1, n, 3, 3)) if record_positions else None
    eye = np.eye(n, dtype=bool)[None]

    def measure(k: int) -> None:
        x = state.x.reshape(r, n, 3)
        e = x - goals_all.g[k][None]
        dist[:, k, :] = np.sqrt(dot3(e, e))
        views[:, k, :] = vertices_in_view(
            x, state.R.reshape(r, n, 3, 3), axes, np.broadcast_to(verts_all[k], (r, 8, 3)), mission.camera
        )
        rel = x[:, :, None, :] - x[:, None, :, :]
        d = np.sqrt(dot3(rel, rel))
        d = np.where(eye, np.inf, d)
        min_sep[:, k] = d.min(axis=(1, 2)) if n > 1 else np.inf
        close[:] |= d < mission.collision_distance_m
        if xs is not None and atts is not None:
            xs[:, k] = x
            atts[:, k] = state.R.reshape(r, n, 3, 3)

    measure(0)
    for k in range(k_steps):
        x = state.x.reshape(r, n, 3)
        v = state.v.reshape(r, n, 3)
        noise = None
        if noise_sd > 0.0:
            noise = np.stack([g.normal(0.0, noise_sd, (n, n, 3)) for g in noise_rngs])
        goals = Goals(*(np.broadcast_to(a[k], (r, *a.shape[1:])) for a in
                        (goals_all.g, goals_all.v, goals_all.a, goals_all.v_t, goals_all.a_t, goals_all.j,
                         goals_all.j_t)))
        neigh = Neighbours.from_states(x, v, law.rho, noise)
        cmd = formation_command(
            k * dk, x, v, state.R.reshape(r, n, 3, 3), goals, neigh, np.broadcast_to(heading_all[k], (r, 3)), law
        )
        sp.data[:] = cmd.setpoint().data
        advance_inplace(state, sp, packed, mission.dt, mission.substeps, True, parallel, cmd_buf, wr_buf, sat_buf)
        sat_count += sat_buf.reshape(r, n)
        measure(k + 1)

    iu = np.triu_indices(n, 1)
    return ChunkResult(
        mission=mission.name,
        run_start=run_start,
        dist=dist.astype(np.float32),
        views=views,
        min_sep=min_sep.astype(np.float32),
        settle_s=settle_times(dist, mission.epsilon_m, dk),
        converge_s=settle_times(dist, mission.converge_m, dk),
        collisions=close[:, iu[0], iu[1]].sum(axis=1).astype(np.int64),
        final_err=dist[:, -1, :].copy(),
        saturated_frac=sat_count / max(k_steps, 1),
        x=xs,
        att=atts,
    )
