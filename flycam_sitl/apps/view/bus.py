"""The live view's Zenoh side: the target state and the agents present, with the mission's formation (optional)."""

from __future__ import annotations

import argparse
import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.apps.view.source import Formation, Frame, Snapshot, TargetView, vehicle_columns
from flycam_sitl.core import so3
from flycam_sitl.core.state import SL_X


@dataclass
class Bus:
    """Zenoh watchers (None without ``--zenoh``) and the formation (None without ``--mission``)."""

    watch: TargetWatch | None = None
    agents: NeighbourTable | None = None
    formation: Formation | None = None


@contextlib.contextmanager
def open_bus(zenoh_config: str | None, fleet: str | None, offsets: np.ndarray | None,
             args: argparse.Namespace | None = None) -> Iterator[Bus]:  # fmt: skip
    """Subscribe to the fleet's target and agent states for the block's duration (nothing without a config); the
    zenoh security options of ``args`` (or the FLYCAM_ZENOH_* environment) apply."""
    formation = Formation(offsets) if offsets is not None else None
    if zenoh_config is None or fleet is None:
        yield Bus(formation=formation)
        return
    from flycam_sitl.adapters.zenoh_bus import session
    from flycam_sitl.apps.bus_setup import zenoh_config as config_with_security

    watch = TargetWatch(stale_after_s=2.0)
    agents = NeighbourTable(own_id=-1, stale_after_s=2.0)
    with session.open_session(config_with_security(zenoh_config, args)) as z:
        with watch.attached(z, fleet), agents.attached(z, fleet):
            yield Bus(watch, agents, formation)


MAX_EXTRAPOLATION_S = 1.0


def _target(frame: Frame, bus: Bus, t_truth: float, x: np.ndarray) -> None:
    tgt: Any = bus.watch.latest() if bus.watch is not None else None
    if tgt is None:
        return
    # the target sample is a few tens of ms older than the truth: bring it to the truth's sim time (at 2 m/s,
    # 50 ms of lag would read as 0.1 m of formation error)
    dt = float(np.clip(t_truth - tgt.t, -MAX_EXTRAPOLATION_S, MAX_EXTRAPOLATION_S))
    pos = tgt.x + tgt.v * dt + 0.5 * tgt.a * dt * dt
    r = so3.quat_to_R(np.asarray(tgt.q, dtype=np.float64)[None])[0]
    yaw = math.atan2(r[1, 0], r[0, 0]) + float(tgt.omega[2]) * dt
    started = tgt.started
    frame.target = TargetView(round(float(pos[0]), 2), round(float(pos[1]), 2), round(math.degrees(yaw), 1),
                              float(tgt.size[0]), float(tgt.size[1]),
                              round(t_truth - float(tgt.t0), 2) if started else None)  # fmt: skip
    if bus.formation is not None:
        slots = bus.formation.slots(pos, yaw)
        frame.slots = np.round(slots[:, :2], 2).tolist()
        frame.error = np.round(bus.formation.errors(x, slots), 3).tolist()


def build_frame(seq: int, state: str, session: int, snap: Snapshot | None, bus: Bus) -> Frame:
    frame = Frame(seq, state, session)
    if snap is None:
        return frame
    vehicle_columns(frame, snap)
    if bus.agents is not None:
        frame.agents = len(bus.agents.present())
    _target(frame, bus, snap.t, snap.rows[:, SL_X])
    return frame
