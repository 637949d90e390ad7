"""The campaign engine: all runs of a chunk of one mission as ONE batch of runs x cameras vehicles.

Per law update (every dk) the whole batch goes through exactly the code the agents and the SITL fleet use:
``core.formation`` (the law, batched over runs and cameras), one ``core.sim.advance_inplace`` call (Lee controller,
mixer, rigid body at the mission's physics rate, n = physics_rate * dk steps with the setpoint propagated),
``core.target`` (the target), ``core.camera`` (the view metric) and ``core.metrics`` (goal error, settle time,
separation). Nothing here re-implements any of them. With an autopilot (``Feeding``, apps/campaign/autopilot.py)
the law's step goes through the SITL fleet's envelope and frame loop instead of straight into the Lee controller.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.apps.campaign.autopilot import Autopilot, EnvelopeFeed, Feeding
from flycam_sitl.apps.campaign.initial import STREAM_NOISE, initial_poses, run_rng
from flycam_sitl.core.airframe import Airframe
from flycam_sitl.core.camera import camera_axes_body, vertices_in_view
from flycam_sitl.core.formation import Goals, Neighbours, formation_command, goal_kinematics
from flycam_sitl.core.metrics import goal_error, min_separation, pair_distances, settle_times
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


def team_goals(mission: Mission, target: TargetState) -> Goals:
    """Goals of the mission's slots for a (T,)-batched target: (T, N, 3)."""
    return goal_kinematics(target, mission.formation.offsets())


def initial_state(mission: Mission, airframe: Airframe, seed: int, run_start: int, count: int) -> VehicleState:
    xs, yaws = zip(*(initial_poses(mission, seed, r) for r in range(run_start, run_start + count)), strict=True)
    x0 = np.concatenate(xs, axis=0)
    yaw = np.concatenate(yaws, axis=0)
    return VehicleState.hovering(x0, airframe.mass, airframe.gravity, yaw)


@dataclass(frozen=True)
class Reference:
    """What is the same for every run of a mission, at each law time t_k = k dk, k = 0..K."""

    t: F64  # (K+1,) law times (s)
    goals: Goals  # (K+1, N, 3) goal kinematics of the slots
    vertices: F64  # (K+1, 8, 3) target vertices
    heading: F64  # (K+1, 3) target heading
    axes: F64  # (N, 3) camera axes in the body frame

    @classmethod
    def of(cls, mission: Mission) -> Reference:
        size = mission.target.size
        t = np.arange(mission.steps + 1, dtype=np.float64) * mission.dk
        tgt = target_state(mission.target, t)
        return cls(t, team_goals(mission, tgt), target_vertices(tgt, size), tgt.heading,
                   camera_axes_body(mission.formation.offsets(), size))

    def goals_at(self, k: int, runs: int) -> Goals:
        """The goals at step k, broadcast to (runs, N, 3)."""
        at_k = {f.name: getattr(self.goals, f.name)[k] for f in fields(Goals)}
        return Goals(**{name: np.broadcast_to(a, (runs, *a.shape)) for name, a in at_k.items()})


class _Recorder:
    """The per-step measurements of a batch of ``runs`` runs of ``mission``."""

    def __init__(self, mission: Mission, runs: int, record_positions: bool) -> None:
        n = mission.formation.cameras
        k1 = mission.steps + 1
        self.mission = mission
        self.dist = np.empty((runs, k1, n))
        self.views = np.empty((runs, k1, n), dtype=np.uint8)
        self.min_sep = np.empty((runs, k1))
        self.close = np.zeros((runs, n, n), dtype=bool)
        self.xs = np.empty((runs, k1, n, 3)) if record_positions else None
        self.atts = np.empty((runs, k1, n, 3, 3)) if record_positions else None

    def measure(self, k: int, state: VehicleState, ref: Reference) -> None:
        r, _, n = self.dist.shape
        x = state.x.reshape(r, n, 3)
        self.dist[:, k, :] = goal_error(x, ref.goals.g[k][None])
        self.views[:, k, :] = vertices_in_view(x, state.R.reshape(r, n, 3, 3), ref.axes,
                                               np.broadcast_to(ref.vertices[k], (r, 8, 3)), self.mission.camera)
        d = pair_distances(x)
        self.min_sep[:, k] = min_separation(d)
        self.close |= d < self.mission.collision_distance_m
        if self.xs is not None and self.atts is not None:
            self.xs[:, k] = x
            self.atts[:, k] = state.R.reshape(r, n, 3, 3)

    def result(self, run_start: int, ref: Reference, saturated_frac: F64) -> ChunkResult:
        m = self.mission
        iu = np.triu_indices(m.formation.cameras, 1)
        return ChunkResult(
            mission=m.name,
            run_start=run_start,
            dist=self.dist.astype(np.float32),
            views=self.views,
            min_sep=self.min_sep.astype(np.float32),
            settle_s=settle_times(self.dist, ref.t, m.epsilon_m),
            converge_s=settle_times(self.dist, ref.t, m.converge_m),
            collisions=self.close[:, iu[0], iu[1]].sum(axis=1).astype(np.int64),
            final_err=self.dist[:, -1, :].copy(),
            saturated_frac=saturated_frac,
            x=self.xs,
            att=self.atts,
        )


class _Batch:
    """The vehicles of ``count`` runs flown together, with their setpoints, step buffers and range-noise streams;
    with an autopilot, the envelope the agents' setpoints go through (apps/campaign/autopilot.py)."""

    def __init__(self, mission: Mission, af: Airframe, seed: int, run_start: int, count: int,
                 feeding: Feeding) -> None:  # fmt: skip
        n = mission.formation.cameras
        self.mission = mission
        self.runs = count
        self.packed = af.packed()
        self.state = initial_state(mission, af, seed, run_start, count)
        self.sp = Setpoint.zeros(count * n)
        self.cmd_buf = np.empty((count * n, 4))
        self.wr_buf = np.empty((count * n, 4))
        self.sat_buf = np.empty(count * n, dtype=np.bool_)
        self.sat_count = np.zeros((count, n))
        self.noise_rngs = [run_rng(seed, mission, run, STREAM_NOISE) for run in range(run_start, run_start + count)]
        self.feed = None if feeding.autopilot is Autopilot.LEE else EnvelopeFeed(feeding, mission, af, count * n)
        self.frame_sat = np.empty(count * n, dtype=np.bool_)

    def _range_noise(self) -> F64 | None:
        sd = self.mission.sensing.range_noise_m
        if sd <= 0.0:
            return None
        n = self.mission.formation.cameras
        return np.stack([g.normal(0.0, sd, (n, n, 3)) for g in self.noise_rngs])

    def law_step(self, k: int, ref: Reference, parallel: bool | None) -> None:
        """One law update at t_k (eq. 1-6 for every camera) and the flight to t_{k+1} under its setpoints."""
        m = self.mission
        r, n = self.runs, m.formation.cameras
        x = self.state.x.reshape(r, n, 3)
        v = self.state.v.reshape(r, n, 3)
        noise = self._range_noise()
        neigh = Neighbours.from_states(x, v, m.law.rho, noise)
        cmd = formation_command(k * m.dk, x, v, self.state.R.reshape(r, n, 3, 3), ref.goals_at(k, r), neigh,
                                np.broadcast_to(ref.heading[k], (r, 3)), m.law)
        if self.feed is None:
            self.sp.data[:] = cmd.setpoint().data
            advance_inplace(self.state, self.sp, self.packed, m.dt, m.substeps, True, parallel, self.cmd_buf,
                            self.wr_buf, self.sat_buf)
        else:
            self.feed.send(k * m.dk, cmd, self.state, self.sp)
            self.feed.fly(self.state, self.sp, self.packed, parallel, self.cmd_buf, self.wr_buf, self.frame_sat,
                          self.sat_buf)
        self.sat_count += self.sat_buf.reshape(r, n)


def simulate(
    mission: Mission,
    seed: int | None = None,
    run_start: int = 0,
    count: int = 1,
    airframe: Airframe | None = None,
    record_positions: bool = False,
    parallel: bool | None = False,
    feeding: Feeding | None = None,
) -> ChunkResult:
    """Fly runs ``run_start .. run_start + count - 1`` of ``mission`` as one batch and measure them (``feeding``:
    the paper's Lee controller alone, or an autopilot's envelope fed as the agents feed it)."""
    seed = mission.seed if seed is None else seed
    af = load_airframe(mission.airframe_path) if airframe is None else airframe
    ref = Reference.of(mission)
    batch = _Batch(mission, af, seed, run_start, count, feeding or Feeding())
    rec = _Recorder(mission, count, record_positions)
    rec.measure(0, batch.state, ref)
    for k in range(mission.steps):
        batch.law_step(k, ref, parallel)
        rec.measure(k + 1, batch.state, ref)
    return rec.result(run_start, ref, batch.sat_count / max(mission.steps, 1))
