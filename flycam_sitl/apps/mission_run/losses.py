"""What ``fly`` records when one of its processes dies mid-run: a :class:`Loss` per death (who, when, the exit code,
what its vehicle did after: the modes from the vehicle's tlog, the positions from ground truth), and the formation
metrics over the cameras still flying (docs/agent.md, "When a part fails")."""

from __future__ import annotations

import signal
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.mavlink.modes import px4_mode_name
from flycam_sitl.apps.agent.phases import ExitCode

MAV_TYPE_GCS = 6


def exit_name(code: int | None) -> str:
    """SIGKILL for -9, the agent's ExitCode name for its own codes, else "exit N"."""
    if code is None:
        return "running"
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return ExitCode(code).name if code in ExitCode._value2member_map_ else f"exit {code}"


@dataclass(frozen=True)
class ModeChange:
    mission_t_s: float | None  # None: before the target started
    mode: str
    armed: bool


@dataclass
class VehicleAfter:
    """What one camera's vehicle did after its agent died: its modes (tlog) and positions (ground truth, m)."""

    camera: int
    position_at_loss_m: list[float]
    modes: list[ModeChange] = field(default_factory=list)
    position_end_m: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"camera": self.camera, "position_at_loss_m": self.position_at_loss_m,
                "position_end_m": self.position_end_m,
                "modes": [{"mission_t_s": m.mission_t_s, "mode": m.mode, "armed": m.armed} for m in self.modes]}


@dataclass
class Loss:
    """One process that died while ``fly`` ran."""

    process: str  # the child's name: agent2, agents0-2, target, router, sitl
    exit_code: int
    sim_t_s: float  # vehicle time when fly saw it dead
    mission_t_s: float | None  # mission time (since the target started); None: during start-up
    wall_s: float  # time.time() then (matches the tlog stamps)
    vehicles: list[VehicleAfter]  # one per camera it flew (none for the target)
    restarted_sim_t_s: float | None = None  # --restart-agents: when the new process was started
    rejoined_mission_t_s: float | None = None  # ... and when all its cameras were READY again on the bus
    kind: str = "agent"  # agent (an agent or agent host), target, router or sitl (every camera's vehicle rebooted)

    @property
    def agent_ids(self) -> tuple[int, ...]:
        return tuple(v.camera for v in self.vehicles)

    def as_dict(self) -> dict[str, Any]:
        return {
            "process": self.process, "kind": self.kind, "agent_ids": list(self.agent_ids), "exit_code": self.exit_code,
            "exit": exit_name(self.exit_code), "sim_t_s": round(self.sim_t_s, 3),
            "mission_t_s": None if self.mission_t_s is None else round(self.mission_t_s, 3),
            "restarted": self.restarted_sim_t_s is not None,
            "restarted_sim_t_s": self.restarted_sim_t_s, "rejoined_mission_t_s": self.rejoined_mission_t_s,
            "vehicle_after": [v.as_dict() for v in self.vehicles],
        }  # fmt: skip


def modes_after(tlog: Path, sysid: int, wall_from: float, wall_to_mission: Any,
                wall_until: float = float("inf")) -> list[ModeChange]:  # fmt: skip
    """The vehicle's mode changes in its tlog between ``wall_from`` and ``wall_until`` (the mission's end; the first
    entry: its mode then). ``wall_to_mission``: maps a wall time (s since the epoch) to mission time (or None)."""
    from pymavlink import mavutil

    out: list[ModeChange] = []
    if not tlog.exists():
        return out
    conn = mavutil.mavlink_connection(str(tlog))
    try:
        while (msg := conn.recv_match(type="HEARTBEAT")) is not None:
            if msg._timestamp > wall_until:
                break
            if msg.get_srcSystem() != sysid or msg.type == MAV_TYPE_GCS or msg._timestamp < wall_from:
                continue
            mode = px4_mode_name(int(msg.custom_mode))
            armed = bool(msg.base_mode & 128)
            if not out or (out[-1].mode, out[-1].armed) != (mode, armed):
                out.append(ModeChange(wall_to_mission(msg._timestamp), mode, armed))
    finally:
        conn.close()
    return out


def vehicles_after(losses: list[Loss], tlog_dir: Path, x_end: NDArray[np.float64] | None, wall_to_mission: Any,
                   wall_until: float) -> list[str]:  # fmt: skip
    """Fill in each lost camera's modes after the loss (its tlog ``vehicle_NNN.tlog``, sysid = camera + 1, closed by
    now) and its final true position ``x_end[camera]``; returns the tlogs that could not be read."""
    problems = []
    for loss in losses:
        for v in loss.vehicles:
            if x_end is not None:
                v.position_end_m = position(x_end, v.camera)
            tlog = tlog_dir / f"vehicle_{v.camera + 1:03d}.tlog"
            try:
                v.modes = modes_after(tlog, v.camera + 1, loss.wall_s, wall_to_mission, wall_until)
            except (OSError, ValueError) as exc:
                problems.append(f"could not read {tlog}: {exc}")
    return problems


def over_flying(metrics: dict[str, Any], cameras: int, lost: set[int]) -> dict[str, Any]:
    """The formation metrics over the cameras still flying (the others' per-camera entries stay, for the record):
    ``formation_reached`` and the goal-error figures over ``cameras_flying``; ``formation_reached_all_cameras`` over
    all of them."""
    flying = [i for i in range(cameras) if i not in lost]
    ttf = metrics.get("time_to_formation_s", [])
    err = metrics.get("final_goal_error_m", [])
    reached = bool(ttf) and all(ttf[i] is not None for i in flying)
    return {
        "cameras_flying": flying, "cameras_lost": sorted(lost),
        "formation_reached": reached and bool(flying),
        "formation_reached_all_cameras": bool(ttf) and all(v is not None for v in ttf),
        "final_goal_error_flying_max_m": max((err[i] for i in flying), default=None) if err else None,
    }  # fmt: skip


def position(x: NDArray[np.float64], i: int) -> list[float]:
    return [round(float(v), 3) for v in x[i]]
