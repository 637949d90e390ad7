"""Statistics of a mission's runs, accumulated chunk by chunk from the npz files (bounded memory)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.apps.campaign import inference as inf
from flycam_sitl.apps.campaign.claims import ConfigSamples, run_mean
from flycam_sitl.apps.campaign.store import iter_chunks

F64 = NDArray[np.float64]


@dataclass
class MissionStats:
    name: str
    runs: int = 0
    views_sum: F64 | None = None  # (K+1, N)
    views_sq: F64 | None = None
    dist_sum: F64 | None = None
    dist_sq: F64 | None = None
    settle: list[F64] = field(default_factory=list)  # (R, N) pieces
    converge: list[F64] = field(default_factory=list)
    final_err: list[F64] = field(default_factory=list)
    collisions: list[NDArray[np.int64]] = field(default_factory=list)
    run_min_sep: list[F64] = field(default_factory=list)
    saturated: list[F64] = field(default_factory=list)
    views_run: list[F64] = field(default_factory=list)  # (R, N) mean over the flight, per run and camera
    views_run_2nd: list[F64] = field(default_factory=list)  # (R, N) mean over the second half
    team_views_sum: F64 | None = None  # (K+1,) sum over runs of the team's mean vertices in view
    team_views_sq: F64 | None = None

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        views = chunk["views"].astype(np.float64)
        dist = chunk["dist"].astype(np.float64)
        if self.views_sum is None:
            self.views_sum = np.zeros(views.shape[1:])
            self.views_sq = np.zeros(views.shape[1:])
            self.dist_sum = np.zeros(dist.shape[1:])
            self.dist_sq = np.zeros(dist.shape[1:])
        assert self.views_sq is not None and self.dist_sum is not None and self.dist_sq is not None
        self.views_sum += views.sum(axis=0)
        self.views_sq += (views * views).sum(axis=0)
        self.dist_sum += dist.sum(axis=0)
        self.dist_sq += (dist * dist).sum(axis=0)
        self.runs += views.shape[0]
        self.settle.append(chunk["settle_s"])
        self.converge.append(chunk["converge_s"])
        self.final_err.append(chunk["final_err"])
        self.collisions.append(chunk["collisions"])
        self.run_min_sep.append(chunk["min_sep"].min(axis=1).astype(np.float64))
        self.saturated.append(chunk["saturated_frac"])
        self.views_run.append(views.mean(axis=1))
        self.views_run_2nd.append(views[:, views.shape[1] // 2:].mean(axis=1))
        team = views.mean(axis=2)  # (R, K+1)
        if self.team_views_sum is None:
            self.team_views_sum = np.zeros(team.shape[1])
            self.team_views_sq = np.zeros(team.shape[1])
        assert self.team_views_sq is not None
        self.team_views_sum += team.sum(axis=0)
        self.team_views_sq += (team * team).sum(axis=0)

    # -- derived -----------------------------------------------------------------------------------------------
    def _mean_std(self, s: F64 | None, sq: F64 | None) -> tuple[F64, F64]:
        assert s is not None and sq is not None and self.runs > 0
        mean = s / self.runs
        var = np.maximum(sq / self.runs - mean * mean, 0.0)
        return mean, np.sqrt(var)

    def views_mean_std(self) -> tuple[F64, F64]:
        """(K+1, N) mean and standard deviation over runs of the vertices in view."""
        return self._mean_std(self.views_sum, self.views_sq)

    def team_views_mean_std(self) -> tuple[F64, F64]:
        """(K+1,) mean and standard deviation over runs of the team's mean vertices in view (one value per run)."""
        return self._mean_std(self.team_views_sum, self.team_views_sq)

    def dist_mean_std(self) -> tuple[F64, F64]:
        return self._mean_std(self.dist_sum, self.dist_sq)

    def cat(self, name: str) -> np.ndarray:
        parts = getattr(self, name)
        return np.concatenate(parts, axis=0)


def load_stats(out: Path, mission: str) -> MissionStats:
    st = MissionStats(mission)
    for chunk in iter_chunks(out, mission):
        st.add(chunk)
    if st.runs == 0:
        raise FileNotFoundError(f"{out}: no run data for mission {mission!r}")
    return st


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


BOOTSTRAP_SEED = 2015  # fixed: the same campaign gives the same intervals


def _ci(iv: inf.Interval | None) -> list[float] | None:
    return None if iv is None else iv.as_list()


def mean_std(values: np.ndarray) -> dict[str, Any]:
    """Mean, std and 95 % interval of the mean over the finite values. 1-D (one value per run): t interval;
    2-D (runs x cameras, pooled): bootstrap over whole runs (the cameras of one run are not independent)."""
    a = np.asarray(values, dtype=np.float64)
    v = a[np.isfinite(a)]
    if v.size == 0:
        return {"mean": None, "std": None, "n": 0, "ci95": None, "ci_method": None}
    if a.ndim == 1:
        ci, method = inf.t_interval(v), "t"
    else:
        ci, method = inf.cluster_bootstrap_interval(a, BOOTSTRAP_SEED), "bootstrap over runs (BCa)"
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size), "ci95": _ci(ci), "ci_method": method}


def _column_cis(a: np.ndarray) -> list[list[float] | None]:
    """t interval of each column's mean (one value per run)."""
    return [_ci(inf.t_interval(col)) for col in np.asarray(a, dtype=np.float64).T]


def config_samples(st: MissionStats, info: dict[str, Any]) -> ConfigSamples:
    settle = st.cat("settle")
    reached = np.all(np.isfinite(settle), axis=1)
    formation = np.where(reached, np.max(np.nan_to_num(settle, nan=0.0), axis=1), np.nan)
    return ConfigSamples(st.name, str(info.get("trajectory")), int(settle.shape[1]), settle, formation,
                         st.cat("converge"), st.cat("views_run_2nd"), int((st.cat("collisions") > 0).sum()),
                         int(st.runs))


def _intervals(st: MissionStats, sat: F64, run_min: F64) -> dict[str, Any]:
    """95 % intervals of the per-camera and per-run means of a mission's summary entry."""
    settle = st.cat("settle")
    views, views2 = st.cat("views_run"), st.cat("views_run_2nd")
    return {
        "level": inf.LEVEL,
        "stabilization_time_per_camera_s": _column_cis(settle),
        "final_goal_error_per_camera_m": _column_cis(st.cat("final_err")),
        "vertices_in_view_per_camera": _column_cis(views),
        "vertices_in_view_second_half_per_camera": _column_cis(views2),
        "vertices_in_view_team": mean_std(run_mean(views)),
        "vertices_in_view_second_half_team": mean_std(run_mean(views2)),
        "min_separation_run_mean_m": _ci(inf.t_interval(run_min)),
        "rotor_saturation_fraction": _ci(inf.cluster_bootstrap_interval(sat, BOOTSTRAP_SEED)),
    }


def mission_summary(st: MissionStats, info: dict[str, Any]) -> dict[str, Any]:
    """The summary.json entry of one mission."""
    cs = config_samples(st, info)
    settle, converge = cs.camera_time, cs.converge_time
    final_err = st.cat("final_err")
    run_min = st.cat("run_min_sep")
    sat = st.cat("saturated")
    vm, _ = st.views_mean_std()
    k_half = vm.shape[0] // 2
    reached = int(np.isfinite(cs.formation_time).sum())
    conv_run = np.all(np.isfinite(converge), axis=1)
    conv_time = np.where(conv_run, np.max(np.nan_to_num(converge, nan=0.0), axis=1), np.nan)
    per_cam_settle = [_num(float(np.nanmean(c))) if np.isfinite(c).any() else None for c in settle.T]
    return {
        "mission": st.name,
        "trajectory": info.get("trajectory"),
        "cameras": cs.cameras,
        "runs": cs.runs,
        "seed": info.get("seed"),
        "epsilon_m": info.get("epsilon_m"),
        "reached_fraction": reached / cs.runs,
        "reached_fraction_ci95": inf.clopper_pearson(reached, cs.runs).as_list(),
        "camera_reached_fraction": float(np.isfinite(settle).mean()),
        "stabilization_time_s": {**mean_std(settle), "per_camera_mean": per_cam_settle},
        "formation_time_s": mean_std(cs.formation_time),
        "convergence": {
            "tolerance_m": info.get("converge_m"),
            "reached_fraction": float(conv_run.mean()),
            "camera_time_s": mean_std(converge),
            "formation_time_s": mean_std(conv_time),
        },
        "min_separation_m": float(run_min.min()),
        "min_separation_run_mean_m": float(run_min.mean()),
        "collision_distance_m": info.get("collision_distance_m"),
        "collisions": int(st.cat("collisions").sum()),
        "collision_runs": cs.collision_runs,
        "collision_run_rate_ci95": inf.clopper_pearson(cs.collision_runs, cs.runs).as_list(),
        "mean_vertices_in_view": [float(x) for x in vm.mean(axis=0)],
        "mean_vertices_in_view_second_half": [float(x) for x in vm[k_half:].mean(axis=0)],
        "final_goal_error_m": {"median": float(np.median(final_err)), "max": float(final_err.max()),
                               "per_camera_mean": [float(x) for x in final_err.mean(axis=0)]},
        "rotor_saturation_fraction": float(sat.mean()),
        "ci95": _intervals(st, sat, run_min),
        "duration_s": info.get("duration_s"),
        "dk_s": float(info["dk_s"]),
        "wall_s": info.get("wall_s"),
    }
