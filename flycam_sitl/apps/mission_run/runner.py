"""The ``fly`` orchestration: ports, children, the zenoh router, ground-truth recording, progress, outputs."""

from __future__ import annotations

import json
import random
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flycam_sitl.adapters.config.agents import AgentHost, AgentSettings, SetpointKind, dump_agent_host
from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.ports import free_address_plan
from flycam_sitl.adapters.zenoh_bus import keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.apps.mission_run import metrics as mx
from flycam_sitl.apps.mission_run.children import Child, cpu_seconds
from flycam_sitl.apps.mission_run.plots import plot_all
from flycam_sitl.apps.mission_run.startup import HOLDUP_AFTER_S, HOLDUP_EVERY_S, describe, holdups
from flycam_sitl.apps.replay.draw import Flight
from flycam_sitl.apps.replay.render import draw_flight
from flycam_sitl.apps.view.launch import view_argv
from flycam_sitl.core.state import VehicleState

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.config import FleetConfig


class Runner:
    def __init__(self, mission: Mission, out: Path, duration: float, speed: float = 1.0,
                 startup_timeout: float = 120.0, progress: bool = True, setpoint: str = "va",
                 accel_lead: float = 0.2, agent_hosts: int = 0, view_port: int | None = None) -> None:  # fmt: skip
        self.mission = mission
        self.out = out
        self.duration = duration
        self.speed = speed
        self.startup_timeout = startup_timeout
        self.progress = progress
        self.setpoint = setpoint
        self.accel_lead = accel_lead
        self.agent_hosts = agent_hosts  # 0: one agent process per drone; K: the agents in K hosts (docs/agent.md)
        self.view_port = view_port  # serve the live view (docs/view.md) on this port
        self.children: list[Child] = []
        self.fleet: Any = None
        self.cpu: dict[str, float] = {}
        self.agent_logs: dict[int, Path] = {}  # agent id -> the log of the process that runs it
        self._holdup_said = -HOLDUP_EVERY_S  # start-up wall time at which fly last named the cameras not READY

    def _say(self, text: str) -> None:
        if self.progress:
            print(text, flush=True)

    def run(self) -> dict[str, Any]:
        from flycam_sitl.apps.sitl import FleetConfig, FleetProcess

        m = self.mission
        n = m.formation.cameras
        out = self.out
        (out / "logs").mkdir(parents=True, exist_ok=True)
        (out / "tlogs").mkdir(parents=True, exist_ok=True)
        (out / "agents").mkdir(parents=True, exist_ok=True)
        rng = random.Random()
        plan = free_address_plan(n, rng)  # every port of the addressing rule free (adapters/mavlink/addressing.py)
        base, gcs = plan.base_port, plan.gcs_port
        router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
        zfile = session.write_client_config(out / "zenoh.json5", router)
        fleet_name = keys.check_fleet(m.name)
        # the paper's random spatial initialisation, exactly as run 0 of a campaign draws it: each drone stands on
        # the ground below its initial point and takes off to its initial altitude
        from flycam_sitl.apps.campaign.initial import initial_poses

        start, _yaw = initial_poses(m, m.seed, 0)
        cfg = FleetConfig(
            vehicles=n, airframe=m.airframe_path, base_port=base, gcs_port=gcs, api_local_base=plan.api_local_base,
            gcs_local_base=plan.gcs_local_base, sysid_base=plan.sysid_base, speed=self.speed, tlog_dir=out / "tlogs",
            seed=m.seed,
            physics_rate=m.physics_rate_hz, spawn=tuple((float(q[0]), float(q[1])) for q in start),
        )
        self._say(f"fly {m.name}: {n} drones, speed x{self.speed:g}, {self.duration:g} s of mission -> {out}")
        sitl_log = open(out / "logs" / "sitl.log", "wb")  # noqa: SIM115 - closed below
        fleet = FleetProcess(cfg, stderr=sitl_log.fileno())
        self.fleet = fleet
        try:
            fleet.start()
            _t, _rows, spawn = fleet.truth()
            mpath = str(m.path)
            if self.view_port is not None:
                argv = view_argv(cfg.truth_shm or "", self.view_port, str(zfile), fleet_name, mpath)
                self.children.append(Child("view", argv, out / "logs" / "view.log"))
                self._say(f"  live view: http://127.0.0.1:{self.view_port}/")
            self.children.append(Child("target", [
                "target", "--mission", mpath, "--zenoh", str(zfile), "--fleet", fleet_name,
                "--clock", f"mavlink:udpin:127.0.0.1:{gcs}", "--wait-agents", str(n)], out / "logs" / "target.log"))
            for name, log_name, host in self._agent_hosts(cfg, spawn, start, zfile, fleet_name):
                cfg_path = dump_agent_host(host, out / "agents" / f"{log_name}.toml")
                log_path = out / "logs" / f"{log_name}.log"
                self.agent_logs |= {a.agent_id: log_path for a in host.agents}
                self.children.append(Child(name, ["agent", "--config", str(cfg_path)], log_path))
            # every child is running: only now open a zenoh session in this process
            with session.open_session(session.router_config(router)) as z:
                watch = TargetWatch(stale_after_s=2.0)
                agents = NeighbourTable(own_id=-1, stale_after_s=2.0)
                with watch.attached(z, fleet_name), agents.attached(z, fleet_name):
                    rec = self._record(fleet, watch, agents)
        finally:
            cpu = {c.name: c.cpu_seconds() for c in self.children}
            if fleet.proc is not None:
                cpu["sitl"] = cpu_seconds(fleet.proc.pid)
            self.cpu = {k: round(v, 2) for k, v in cpu.items() if v is not None}
            codes = {c.name: c.stop() for c in self.children}
            fleet.stop()
            sitl_log.close()
        return self._finish(rec, codes)

    def _agent_hosts(self, cfg: FleetConfig, spawn: np.ndarray, start: np.ndarray, zfile: Path,
                     fleet: str) -> list[tuple[str, str, AgentHost]]:  # fmt: skip
        """(child name, log name, agent file contents) of every agent process: one per drone, or (agent_hosts = K)
        K multi-agent hosts of contiguous id ranges. Agent i flies vehicle i (its sysid and API port by the fleet's
        addressing rule, ``cfg.address(i)``) from its spawn point up to its initial altitude."""
        n = self.mission.formation.cameras
        groups = ([[i] for i in range(n)] if self.agent_hosts <= 0 else
                  [[int(i) for i in g] for g in np.array_split(np.arange(n), min(self.agent_hosts, n)) if len(g)])
        out = []
        for g in groups:
            agents = tuple(AgentSettings(
                agent_id=i, mavlink_url=f"udpin:127.0.0.1:{cfg.address(i).api_port}", sysid=cfg.address(i).sysid,
                local_origin=(float(spawn[i][0]), float(spawn[i][1]), float(spawn[i][2])),
                takeoff_altitude=float(-start[i, 2]), duration_s=self.duration + 5.0,
                setpoint_kind=SetpointKind(self.setpoint), accel_lead_s=self.accel_lead,
            ) for i in g)  # fmt: skip
            a, b = g[0], g[-1]
            name, log_name = (f"agent{a}", f"agent_{a}") if len(g) == 1 else (f"agents{a}-{b}", f"agents_{a}-{b}")
            out.append((name, log_name, AgentHost(mission=self.mission.path, agents=agents, zenoh=zfile, fleet=fleet)))
        return out

    def _record(self, fleet: Any, watch: TargetWatch, agents: NeighbourTable) -> dict[str, Any]:

        m = self.mission
        dk = m.dk
        ts: list[float] = []
        xs: list[np.ndarray] = []
        Rs: list[np.ndarray] = []  # noqa: N806
        wall0 = time.monotonic()
        t_next = 0.0
        t0: float | None = None
        last_print = 0.0
        started_wall: float | None = None
        poll = min(0.01, dk / self.speed / 4)
        while True:
            time.sleep(poll)
            now = time.monotonic()
            for c in self.children:
                if not c.alive:
                    raise RuntimeError(f"{c.name} exited with code {c.proc.returncode}: {c.tail()}")
            if fleet.proc is not None and fleet.proc.poll() is not None:
                raise RuntimeError(f"the SITL fleet exited with code {fleet.proc.returncode}; see {self.out / 'logs'}")
            t, rows, _spawn = fleet.truth()
            if t0 is None:
                tgt = watch.latest()
                if tgt is not None and tgt.started:
                    t0 = tgt.t0
                    started_wall = now
                    self._say(f"  target started at sim t={t0:.2f} s (take-off and offboard took "
                              f"{now - wall0:.1f} s wall)")  # fmt: skip
                else:
                    self._watch_start(now - wall0, rows, agents)
            if t >= t_next:
                st = VehicleState(rows)
                ts.append(t)
                xs.append(st.x.copy())
                Rs.append(st.R.copy())
                t_next = t + dk - 1e-9 if t > t_next + dk else t_next + dk
            if t0 is not None and t - t0 >= self.duration:
                break
            if self.progress and now - last_print >= 1.0:
                last_print = now
                self._progress(ts[-1] if ts else t, t0, xs, agents, wall0, started_wall)
        return {"t": np.array(ts), "x": np.array(xs), "R": np.array(Rs), "t0": t0, "crashes": fleet.crashes(),
                "wall_s": time.monotonic() - wall0,
                "mission_wall_s": time.monotonic() - (started_wall or wall0)}  # fmt: skip

    def _watch_start(self, waited: float, rows: np.ndarray, agents: NeighbourTable) -> None:
        """While the target waits for its agents: name the cameras not READY (after HOLDUP_AFTER_S, then every
        HOLDUP_EVERY_S), and fail with them named once the start-up timeout expires."""
        due = waited >= HOLDUP_AFTER_S and waited - self._holdup_said >= HOLDUP_EVERY_S
        if not due and waited <= self.startup_timeout:
            return
        st = VehicleState(rows)
        waiting = holdups(self.mission.formation.cameras, agents.present(), st.x, st.v, self.agent_logs)
        if waited > self.startup_timeout:
            raise RuntimeError(f"the target did not start within {self.startup_timeout:g} s: {describe(waiting)}; "
                               f"see {self.out / 'logs'}")  # fmt: skip
        self._holdup_said = waited
        self._say(f"  after {waited:.0f} s {describe(waiting)}")

    def _progress(self, t: float, t0: float | None, xs: list[np.ndarray], agents: NeighbourTable, wall0: float,
                  started_wall: float | None) -> None:  # fmt: skip
        from flycam_sitl.adapters.zenoh_bus import codec

        m = self.mission
        present = agents.present()
        ready = {s.agent_id for s in present if s.flags & codec.FLAG_READY}
        if t0 is None:
            alt = -np.array(xs[-1])[:, 2] if xs else np.zeros(0)
            waiting = sorted(set(range(m.formation.cameras)) - ready)
            self._say(f"  t={t:6.2f} s  start-up: {len(ready)}/{m.formation.cameras} agents ready (waiting for "
                      f"{waiting}), altitudes {np.round(alt, 1).tolist()}")  # fmt: skip
            return
        tm = t - t0
        s = mx.series(m, np.array([tm]), np.array(xs[-1:]), np.eye(3)[None, None].repeat(len(xs[-1]), 1))
        err = s.goal_error[0]
        rtf = tm / max(time.monotonic() - (started_wall or wall0), 1e-6)
        self._say(f"  mission t={tm:6.2f}/{self.duration:g} s  goal error mean {err.mean():.4f} max {err.max():.4f} m"
                  f"  min sep {s.separation[0]:.2f} m  agents {len(present)}  speed x{rtf:.2f}")  # fmt: skip

    def _finish(self, rec: dict[str, Any], codes: dict[str, int]) -> dict[str, Any]:
        m = self.mission
        t0 = rec["t0"]
        keep = rec["t"] >= t0
        t = rec["t"][keep] - t0
        x, R = rec["x"][keep], rec["R"][keep]  # noqa: N806
        s = mx.series(m, t, x, R)
        extra = {
            "speed": self.speed, "setpoint": self.setpoint, "accel_lead_s": self.accel_lead,
            "wall_s": round(rec["wall_s"], 2),
            "real_time_factor": round(float(t[-1]) / max(rec["mission_wall_s"], 1e-9), 3) if len(t) else None,
            "target_t0_sim_s": t0, "exit_codes": codes, "process_cpu_s": self.cpu,
        }
        metrics = mx.summarize(m, s, x, extra, crashes=rec["crashes"])
        (self.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        np.savez_compressed(self.out / "truth.npz", t=t, x=x, R=R, goal_error=s.goal_error, views=s.views,
                            mission=str(m.path.resolve()))  # fmt: skip
        plot_all(s, self.out, m.name, m.epsilon_m)
        if len(t):  # trajectories.png and flight.gif (flycam-sitl replay redraws them from truth.npz)
            draw_flight(Flight(m, t, x, R, s.views, label=m.name), self.out)
        self._say(f"  formation reached: {metrics['formation_reached']}  time to formation "
                  f"{metrics['time_to_formation_s']}  min separation {metrics['min_separation_m']:.2f} m  "
                  f"collisions {len(metrics['collisions'])}  views {np.round(metrics['mean_vertices_in_view'], 2)}")
        return metrics
