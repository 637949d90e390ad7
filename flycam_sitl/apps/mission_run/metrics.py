"""Mission metrics from ground truth (SITL states) and the target's trajectory, with the science core's functions.

Recorded arrays: ``t`` (K,) mission time (s since the target started), ``x`` (K, N, 3) positions in the mission
frame, ``R`` (K, N, 3, 3) attitudes. Definitions (docs/agent.md, "Metrics"; goal error, settle time and separation
are core.metrics, the same functions the campaign engine uses):
- goal error d_i(k) = |x_i(k) - g_i(k)| with g from core.formation.goal_kinematics (eq. 6);
- a camera reached the formation if d_i < epsilon from some k until the end; time_to_formation_s is that k's time;
- min_separation_m: smallest centre distance between any two drones over the mission;
- collisions: pairs ever closer than the mission's collision_distance_m (centre to centre);
- vertices in view: core.camera.vertices_in_view with the cameras mounted by core.camera.camera_axes_body;
- traffic passes: per camera whose agent died, its closest approach to any other camera while it flew without its
  agent (traffic: from its loss to its agent's rejoin or the end), and how many of those were under the collision
  distance (``traffic_passes``);
- crashes: per drone, hard touchdowns the SITL counted in its ground truth (apps/sitl/crash.py), whole flight;
- goal_error_last5_m / goal_error_last5_max_m: per camera, the mean / largest goal error over the last LAST_S of the
  mission (the hold of the formation, where estimate noise sets the floor).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.config.world import WorldSpec
from flycam_sitl.core.camera import camera_axes_body, vertices_in_view
from flycam_sitl.core.formation import goal_kinematics
from flycam_sitl.core.metrics import goal_error, min_separation, pair_distances, settle_times
from flycam_sitl.core.target import target_state, target_vertices

LAST_S = 5.0  # s at the end of the mission of goal_error_last5_m


def world_summary(w: WorldSpec) -> dict[str, Any]:
    """The world settings a run's numbers depend on (metrics.json ``world``)."""
    return {"noise": w.noise.name.lower(), "clock_offset_s": w.clock_offset_s, "clock_drift_ppm": w.clock_drift_ppm,
            "home_alt_bias_m": w.home_alt_bias_m, "failsafe_clock": w.failsafe_clock.value,
            "px4_param_interval_s": w.px4_param_interval_s, "windy": w.windy,
            "link_loss_pct": w.link.loss_pct}  # fmt: skip


@dataclass(frozen=True)
class Series:
    t: np.ndarray  # (K,)
    goal_error: np.ndarray  # (K, N)
    views: np.ndarray  # (K, N) int
    separation: np.ndarray  # (K,) min pairwise distance


def series(mission: Mission, t: np.ndarray, x: np.ndarray, R: np.ndarray) -> Series:  # noqa: N803
    offsets = mission.formation.offsets()
    ts = target_state(mission.target, t)
    goals = goal_kinematics(ts, offsets)
    err = goal_error(x, goals.g)
    verts = target_vertices(ts, mission.target.size)
    axes = camera_axes_body(offsets, mission.target.size)
    views = vertices_in_view(x, R, axes, verts, mission.camera)
    return Series(t, err, views, min_separation(pair_distances(x)))


def _settle_times(t: np.ndarray, err: np.ndarray, tol: float) -> list[float | None]:
    """Per camera, the time from which ``err`` (K, N) stays below ``tol`` until the end (None if it ends above)."""
    return [None if np.isnan(v) else float(v) for v in settle_times(err, t, tol)]


def summarize(mission: Mission, s: Series, x: np.ndarray, extra: dict[str, Any] | None = None,
              crashes: list[int] | None = None) -> dict[str, Any]:
    n = mission.formation.cameras
    eps = mission.epsilon_m
    ttf = _settle_times(s.t, s.goal_error, eps)
    conv = _settle_times(s.t, s.goal_error, mission.converge_m)
    collisions = []
    if n > 1:
        d = pair_distances(x)
        for i in range(n):
            for j in range(i + 1, n):
                close = np.flatnonzero(d[:, i, j] < mission.collision_distance_m)
                if len(close):
                    k = int(close[np.argmin(d[close, i, j])])
                    collisions.append({"pair": [i, j], "t_s": float(s.t[k]), "distance_m": float(d[k, i, j])})
    last = s.t >= (s.t[-1] - LAST_S if len(s.t) else 0.0)
    out: dict[str, Any] = {
        "mission": mission.name,
        "cameras": n,
        "duration_s": float(s.t[-1]) if len(s.t) else 0.0,
        "samples": int(len(s.t)),
        "epsilon_m": eps,
        "formation_reached": all(v is not None for v in ttf),
        "time_to_formation_s": ttf,
        "converge_m": mission.converge_m,
        "time_to_converge_s": conv,
        "final_goal_error_m": [float(v) for v in s.goal_error[-1]] if len(s.t) else [],
        "goal_error_last5_m": [float(v) for v in s.goal_error[last].mean(axis=0)] if len(s.t) else [],
        "goal_error_last5_max_m": [float(v) for v in s.goal_error[last].max(axis=0)] if len(s.t) else [],
        "min_separation_m": float(np.min(s.separation)) if len(s.t) else None,
        "safety_distance_m": mission.collision_distance_m,
        "collisions": collisions,
        "mean_vertices_in_view": [float(v) for v in s.views.mean(axis=0)] if len(s.t) else [],
        "crashes": list(crashes) if crashes is not None else [0] * n,
    }
    if extra:
        out.update(extra)
    return out


def traffic_passes(losses: list[Any], t: np.ndarray, x: np.ndarray, collision_m: float,
                   t0_sim: float) -> dict[str, Any]:  # fmt: skip
    """The closest pass of every lost camera (traffic) to another camera while it flew without its agent: ``losses``
    (mission_run.losses.Loss), ``t`` (K,) mission time, ``x`` (K, N, 3); ``t0_sim`` maps a loss's sim time to
    mission time. ``collisions`` counts the passes under ``collision_m``."""
    passes = []
    n = x.shape[1] if x.ndim == 3 else 0
    for loss in losses:
        if loss.kind != "agent":  # a vehicle without its agent is traffic; a rebooted fleet's vehicles are not
            continue
        start = loss.sim_t_s - t0_sim
        end = loss.rejoined_mission_t_s if loss.rejoined_mission_t_s is not None else np.inf
        k = np.flatnonzero((t >= start) & (t <= end))
        for i in loss.agent_ids:
            if not len(k) or n < 2:
                continue
            d = np.linalg.norm(x[k] - x[k, i : i + 1], axis=-1)  # (K', N)
            d[:, i] = np.inf
            kk, j = np.unravel_index(int(np.argmin(d)), d.shape)
            passes.append({"camera": int(i), "other": int(j), "mission_t_s": round(float(t[k[kk]]), 3),
                           "distance_m": round(float(d[kk, j]), 3), "from_mission_t_s": round(float(t[k[0]]), 3),
                           "to_mission_t_s": round(float(t[k[-1]]), 3)})  # fmt: skip
    return {"passes": passes, "collision_distance_m": collision_m,
            "collisions": sum(1 for p in passes if p["distance_m"] < collision_m)}  # fmt: skip
