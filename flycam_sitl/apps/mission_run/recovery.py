"""What ``fly`` does when one of its parts dies mid-run: a :class:`losses.Loss` recorded, the part started again
where that is asked for or always right, and the time its cameras are back on the bus.

- an agent or agent host: restarted with ``--restart-agents`` (at most MAX_RESTARTS times per process); it re-finds
  its vehicle in the failsafe and takes it back;
- the target: not restarted (the agents hold);
- the router (mission_run/router_child.py): always restarted on the same port, as it holds no state; its clients
  reconnect by themselves;
- the SITL fleet (mission_run/sitl_restart.py): restarted on the same ports with ``--restart-sitl``, else the run
  ends FAILED.

The router and the SITL count as crash-looping after RESTART_LIMIT restarts within RESTART_WINDOW_S of wall time:
then they are not started again. A restarted part is back (``rejoined_mission_t_s``) once every camera it concerns
(an agent process's own; every camera for the router and the SITL) publishes READY with a state newer than the
restart."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flycam_sitl.adapters.mavlink.team_time import sim_of
from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable
from flycam_sitl.apps.mission_run import losses as ls
from flycam_sitl.apps.mission_run import router_child
from flycam_sitl.apps.mission_run.children import Child, Crew
from flycam_sitl.apps.mission_run.sitl_restart import RESTART_LIMIT, RESTART_WINDOW_S, FlySitl, crash_looping
from flycam_sitl.core.state import VehicleState

MAX_RESTARTS = 3  # --restart-agents: restarts of one agent process per run


class Recovery:
    def __init__(self, crew: Crew, cameras: int, logs: Path, utc_start: float, restart_agents: bool,
                 restart_sitl: bool, say: Callable[..., None]) -> None:  # fmt: skip
        self.crew = crew
        self.cameras = cameras
        self.logs = logs
        self.utc_start = utc_start
        self.restart_agents = restart_agents
        self.restart_sitl = restart_sitl
        self.say = say
        self.losses: list[ls.Loss] = []
        self._router_restarts: list[float] = []  # wall (monotonic) times the router was started again

    def on_death(self, child: Child, t: float, rows: np.ndarray, t0: float | None) -> None:
        """Record a dead child (at sim time ``t``; ``t0``: the target's start, None before) and restart it if it is
        an agent process and --restart-agents asks, or the router (unless crash-looping)."""
        x = VehicleState(rows).x
        tm = None if t0 is None else t - t0
        is_router = child.name == router_child.NAME
        kind = "router" if is_router else "agent" if child.agent_ids else "target"
        loss = ls.Loss(child.name, int(child.proc.returncode), t, tm, time.time(),
                       [ls.VehicleAfter(i, ls.position(x, i)) for i in child.agent_ids], kind=kind)  # fmt: skip
        self.losses.append(loss)
        when = "during start-up" if tm is None else f"at mission t={tm:.2f} s"
        what = {"agent": f"camera(s) {list(child.agent_ids)}", "target": "the target (the agents hold)",
                "router": "the bus (every agent holds on what it last heard)"}[kind]  # fmt: skip
        self.say(f"  {child.name} exited with code {loss.exit_code} ({ls.exit_name(loss.exit_code)}) {when}: "
                 f"flying on without {what}; last log: {child.tail(2)}")  # fmt: skip
        now = time.monotonic()
        if is_router and not crash_looping(self._router_restarts, now):
            self._router_restarts.append(now)
            self.crew.restart(child)
            loss.restarted_sim_t_s = round(t, 3)
            self.say("  restarted the router on the same port (its clients reconnect by themselves)")
        elif self.restart_agents and child.agent_ids and child.restarts < MAX_RESTARTS:
            new = self.crew.restart(child)
            loss.restarted_sim_t_s = round(t, 3)
            self.say(f"  restarted {new.name} (restart {new.restarts} of at most {MAX_RESTARTS})")

    def on_sitl_death(self, fleet: FlySitl, t0: float | None) -> None:
        """A dead SITL fleet ends the run (RuntimeError), or with --restart-sitl is started again on the same ports
        (every vehicle rebooted on the ground; a loss of every camera until all are READY again)."""
        code = fleet.proc.returncode if fleet.proc is not None else None
        if not self.restart_sitl or not fleet.may_restart(time.monotonic()):
            why = "" if not self.restart_sitl else f" (restarted {RESTART_LIMIT} times within {RESTART_WINDOW_S:g} s)"
            raise RuntimeError(f"the SITL fleet exited with code {code}{why}; see {self.logs}")
        t, rows, _spawn = fleet.truth()  # its last state: the block outlives the process
        x = VehicleState(rows).x
        tm = None if t0 is None else t - t0
        loss = ls.Loss("sitl", int(code or 0), t, tm, time.time(),
                       [ls.VehicleAfter(i, ls.position(x, i)) for i in range(self.cameras)], kind="sitl")  # fmt: skip
        self.losses.append(loss)
        when = "during start-up" if tm is None else f"at mission t={tm:.2f} s"
        self.say(f"  the SITL fleet exited with code {code} ({ls.exit_name(code)}) {when}; starting it again on "
                 "the same ports (every vehicle reboots on the ground)")  # fmt: skip
        back = loss.restarted_sim_t_s = round(fleet.restart(), 3)
        self.say(f"  restarted the SITL fleet (restart {len(fleet.restarts)}; sim time goes on at t={back:.1f} s "
                 f"after an outage of {back - t:.1f} s)")  # fmt: skip

    def check_rejoined(self, agents: NeighbourTable, t0: float | None) -> None:
        """A restarted part is back once every camera it concerns publishes READY again (a state newer than its
        restart); ``agents``: fly's subscription to the agents' states."""
        pending = [loss for loss in self.losses if loss.restarted_sim_t_s is not None
                   and loss.rejoined_mission_t_s is None]  # fmt: skip
        if not pending:
            return
        ready = {}
        for s in agents.present():
            if s.flags & codec.FLAG_READY:
                ready[s.agent_id] = sim_of(s.t, self.utc_start)  # team clock (UTC) -> sim time
        for loss in pending:
            restarted = loss.restarted_sim_t_s or 0.0
            cameras = loss.agent_ids or tuple(range(self.cameras))  # the router: every camera
            if all(ready.get(i, -1.0) > restarted for i in cameras):
                t = max(ready[i] for i in cameras)
                loss.rejoined_mission_t_s = None if t0 is None else round(t - t0, 3)
                what = {"router": "the bus is back: every camera READY again",
                        "sitl": "every camera READY again after the SITL restart"}.get(
                            loss.kind, f"{loss.process} rejoined the formation")  # fmt: skip
                self.say(f"  {what} (mission t={loss.rejoined_mission_t_s} s)")
