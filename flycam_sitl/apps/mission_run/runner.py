"""The ``fly`` orchestration: ports, children, the zenoh router, ground-truth recording, progress, outputs."""

from __future__ import annotations

import contextlib
import os
import random
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flycam_sitl.adapters.config.agents import AgentHost, AgentSettings, SetpointKind, dump_agent_host
from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.mavlink.team_time import sim_of
from flycam_sitl.adapters.zenoh_bus import keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.apps import stopping
from flycam_sitl.apps.console import Reporter
from flycam_sitl.apps.mission_run import losses as ls
from flycam_sitl.apps.mission_run import metrics as mx
from flycam_sitl.apps.mission_run import outputs, router_child
from flycam_sitl.apps.mission_run.children import Child, Crew, cpu_seconds
from flycam_sitl.apps.mission_run.fleet_start import on_free_ports, start_on_free_ports
from flycam_sitl.apps.mission_run.outputs import FlyExit
from flycam_sitl.apps.mission_run.plots import plot_all
from flycam_sitl.apps.mission_run.recording import Recording
from flycam_sitl.apps.mission_run.recovery import Recovery
from flycam_sitl.apps.mission_run.report import holdup_lines, show_progress, summary_rows
from flycam_sitl.apps.mission_run.sitl_restart import FlySitl
from flycam_sitl.apps.mission_run.startup import (
    HOLDUP_AFTER_S,
    HOLDUP_EVERY_S,
    describe,
    fleet_start_timeout,
    holdups,
    startup_over,
)
from flycam_sitl.apps.mission_run.traffic import fleet_traffic
from flycam_sitl.apps.replay.draw import Flight
from flycam_sitl.apps.replay.render import draw_flight
from flycam_sitl.apps.view.launch import view_argv
from flycam_sitl.core.state import VehicleState

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.config import FleetConfig
    from flycam_sitl.apps.traffic.bridge import TrafficBridge


class Runner:
    def __init__(self, mission: Mission, out: Path, duration: float, speed: float = 1.0,
                 startup_timeout: float = 120.0, progress: bool = True, setpoint: str = "va",
                 accel_lead: float = 0.2, agent_hosts: int = 0, restart_agents: bool = False,
                 view_port: int | None = None, autopilot: tuple[str, ...] = ("px4",),
                 signing: tuple[Path, bytes] | None = None, sitl_processes: int = 0, origin: str = "spawn",
                 setpoint_repeat_s: float = 0.25, restart_sitl: bool = False) -> None:  # fmt: skip
        self.mission = mission
        self.origin = origin  # "spawn": given exactly; "home": the agents find them from HOME_POSITION (real drones)
        self.setpoint_repeat_s = setpoint_repeat_s  # the agents' setpoint repeater (apps/agent/repeater.py)
        self.utc_start = float(int(time.time()))  # UTC of sim t = 0 (SYSTEM_TIME): sim t is team time - this
        self.sitl_processes = sitl_processes  # the fleet's worker processes (0: sitl's default; apps/sitl/multi.py)
        self.out = out
        self.duration = duration
        self.speed = speed
        self.startup_timeout = startup_timeout
        self.progress = progress
        self.console = Reporter() if progress else None  # people's console (apps/console.py)
        self.setpoint = setpoint
        self.accel_lead = accel_lead
        self.agent_hosts = agent_hosts  # 0: one agent process per drone; K: the agents in K hosts (docs/agent.md)
        self.restart_agents = restart_agents
        self.restart_sitl = restart_sitl  # a dead SITL fleet is started again on the same ports (sitl_restart.py)
        self.view_port = view_port  # serve the live view (docs/view.md) on this port
        self.signing = signing  # (key file, key): every vehicle link, agent and the target's clock link sign
        self.crew = Crew()
        self.autopilot = autopilot  # the SITL's per-vehicle autopilot list (FleetConfig.autopilot: cycles)
        self.flavours: list[str] = []  # the autopilot of vehicle (camera) i, recorded in metrics.json
        self.fleet: Any = None
        self.rec = Recording()
        self.recovery = Recovery(self.crew, mission.formation.cameras, out / "logs", self.utc_start, restart_agents,
                                 restart_sitl, self._say)  # a part that dies: recorded, restarted (recovery.py)
        self.losses = self.recovery.losses
        self.completed = False
        self.reason: str | None = None  # why the run did not complete
        self.exit = FlyExit.OK
        self._codes: dict[str, int] = {}
        self._lost_at_end: set[int] = set()
        self.unwinding = False  # set once the run stops its processes: a signal then must not interrupt
        self.cpu: dict[str, float] = {}
        self.agent_logs: dict[int, Path] = {}  # agent id -> the log of the process that runs it
        self._holdup_said = -HOLDUP_EVERY_S  # start-up wall time at which fly last named the cameras not READY
        self._hearing_agents = True  # fly still subscribes to the agents' states (_record)
        self.traffic: TrafficBridge | None = None  # vehicles whose agent is gone, on the bus (mission_run/traffic.py)

    def _say(self, *lines: str) -> None:
        if self.console is not None:
            self.console.events(lines)

    def run(self) -> dict[str, Any]:
        """Fly the mission; always write the outputs (also when a part dies, on SIGINT/SIGTERM and when the start
        fails) and set ``exit``. Returns the metrics."""
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        try:
            self._run()
            self.completed = True
        except KeyboardInterrupt as exc:  # the first SIGINT/SIGTERM (apps/stopping.py), at any instant
            self.reason, self.exit = f"interrupted ({exc or 'SIGINT'})", FlyExit.INTERRUPTED
        except Exception as exc:  # noqa: BLE001 - a start-up or SITL failure: written into the outputs
            self.reason, self.exit = str(exc) if isinstance(exc, RuntimeError) else repr(exc), FlyExit.FAILED
        self._unwind()  # signals only noted from here on (fly exits after the outputs)
        if self.completed:
            self.exit = FlyExit.DEGRADED if self.losses else FlyExit.OK
        try:
            return self._finish()
        finally:
            if self.console is not None:
                self.console.close()

    def _unwind(self) -> None:
        """From now on a SIGINT/SIGTERM never interrupts: the processes are being stopped, the outputs written."""
        self.unwinding = True
        stopping.on_stop(lambda _signum: os.write(2, b"flycam-sitl fly: stopping, writing the outputs\n"))

    def _run(self) -> None:
        from flycam_sitl.apps.sitl import FleetConfig

        m = self.mission
        n = m.formation.cameras
        out = self.out
        (out / "logs").mkdir(parents=True, exist_ok=True)
        (out / "tlogs").mkdir(parents=True, exist_ok=True)
        (out / "agents").mkdir(parents=True, exist_ok=True)
        rng = random.Random()
        router_proc, router = router_child.start(self.crew, out)  # boots while the fleet starts
        fleet_name = keys.check_fleet(m.name)
        # the paper's random spatial initialisation, exactly as run 0 of a campaign draws it: each drone stands on
        # the ground below its initial point and takes off to its initial altitude
        from flycam_sitl.apps.campaign.initial import initial_poses

        start, _yaw = initial_poses(m, m.seed, 0)
        cfg = on_free_ports(FleetConfig(  # every port of the addressing rule free (adapters/mavlink/addressing.py)
            vehicles=n, airframe=m.airframe_path, speed=self.speed, tlog_dir=out / "tlogs", seed=m.seed,
            physics_rate=m.physics_rate_hz, spawn=tuple((float(q[0]), float(q[1])) for q in start), world=m.world,
            autopilot=self.autopilot, signing_key=None if self.signing is None else self.signing[1],
            processes=self.sitl_processes, utc_start=self.utc_start,
        ), rng)  # fmt: skip
        self.flavours = [cfg.autopilot_of(i) for i in range(n)]
        self._say(f"fly {m.name}: {n} drones, speed x{self.speed:g}, {self.duration:g} s of mission -> {out}")
        sitl_log = open(out / "logs" / "sitl.log", "wb")  # noqa: SIM115 - closed below
        try:
            # the fleet's start (numba kernels loaded, or compiled on a first run: minutes on a loaded machine) gets
            # the start-up timeout too: a fixed limit killed a first compile every time, so it never got cached
            timeout = fleet_start_timeout(self.startup_timeout)
            first, cfg = start_on_free_ports(cfg, rng, timeout, sitl_log, out / "logs" / "sitl.log",
                                             self._keep_fleet)  # fmt: skip
            fleet = FlySitl(first, self.utc_start, timeout, sitl_log, out / "logs" / "sitl.log", self._keep_fleet)
            _t, _rows, spawn = fleet.truth()
            router_proc, router = router_child.wait_ready(self.crew, router_proc, router, out, timeout)
            zfile = session.write_client_config(out / "zenoh.json5", router)
            mpath = str(m.path)
            if self.view_port is not None:
                argv = view_argv(cfg.truth_shm or "", self.view_port, str(zfile), fleet_name, mpath)
                self.crew.add(Child("view", argv, out / "logs" / "view.log"))
                self._say(f"  live view: http://127.0.0.1:{self.view_port}/")
            self.crew.add(Child("target", [
                "target", "--mission", mpath, "--zenoh", str(zfile), "--fleet", fleet_name,
                "--clock", f"mavlink:udpout:127.0.0.1:{cfg.gcs_local_base}",  # vehicle 0's GCS link, spoken to alone
                "--wait-agents", str(n), *self._key_args()], out / "logs" / "target.log"))
            for name, log_name, host in self._agent_hosts(cfg, spawn, start, zfile, fleet_name):
                cfg_path = dump_agent_host(host, out / "agents" / f"{log_name}.toml")
                log_path = out / "logs" / f"{log_name}.log"
                self.agent_logs |= {a.agent_id: log_path for a in host.agents}
                ids = tuple(a.agent_id for a in host.agents)
                self.crew.add(Child(name, ["agent", "--config", str(cfg_path)], log_path, ids))
            # every child is running: only now open a zenoh session in this process (a client of the router child)
            with session.open_session(session.client_config(router)) as z:
                watch = TargetWatch(stale_after_s=2.0)
                agents = NeighbourTable(own_id=-1, stale_after_s=2.0)
                try:
                    with watch.attached(z, fleet_name), contextlib.ExitStack() as hearing, fleet_traffic(
                            z, cfg, fleet_name, n, m.law.rho, self.signing and self.signing[1]) as self.traffic:
                        hearing.enter_context(agents.attached(z, fleet_name))
                        self._record(fleet, watch, agents, hearing)
                finally:
                    self._stop_children(fleet)  # while the router still runs: their zenoh sessions close at once
        finally:
            if self.fleet is not None:
                self._stop_children(self.fleet)
                self.fleet.stop()
            self._stop_router()  # once fly's own session is closed too
            sitl_log.close()

    def _keep_fleet(self, fleet: Any) -> None:
        self.fleet = fleet

    def _stop_router(self) -> None:
        router = self.crew.named(router_child.NAME)
        if router is not None and "router" not in self._codes:
            self._codes[router.name] = router.stop()

    def _key_args(self) -> list[str]:
        return [] if self.signing is None else ["--signing-key", str(self.signing[0].resolve())]

    def _stop_children(self, fleet: Any) -> None:
        """Stop every child (once; a SIGINT/SIGTERM from now on is ignored by fly's handler)."""
        if self.unwinding:
            return
        self._unwind()
        self._lost_at_end = {i for c in self.crew.children if not c.alive for i in c.agent_ids}
        self._lost_at_end |= {i for loss in self.losses if loss.restarted_sim_t_s is not None
                              and loss.rejoined_mission_t_s is None for i in loss.agent_ids}  # fmt: skip
        cpu = {c.name: c.cpu_seconds() for c in self.crew.children}
        if fleet.proc is not None:
            cpu["sitl"] = cpu_seconds(fleet.proc.pid)
        cpu["fly"] = time.process_time()  # this process: the truth sampling, the traffic bridge, the progress
        self.cpu = {k: round(v, 2) for k, v in cpu.items() if v is not None}
        self._codes = self.crew.stop(keep=(router_child.NAME,))  # the router last (_stop_router)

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
                local_origin=None if self.origin == "home" else (float(spawn[i][0]), float(spawn[i][1]),
                                                                 float(spawn[i][2])),
                geo_origin=cfg.home,
                takeoff_altitude=float(-start[i, 2]), duration_s=self.duration + 5.0,
                setpoint_kind=SetpointKind(self.setpoint), accel_lead_s=self.accel_lead,
                signing_key=None if self.signing is None else self.signing[0].resolve(),
                setpoint_repeat_s=self.setpoint_repeat_s,
            ) for i in g)  # fmt: skip
            a, b = g[0], g[-1]
            name, log_name = (f"agent{a}", f"agent_{a}") if len(g) == 1 else (f"agents{a}-{b}", f"agents_{a}-{b}")
            out.append((name, log_name, AgentHost(mission=self.mission.path, agents=agents, zenoh=zfile, fleet=fleet)))
        return out

    def _record(self, fleet: Any, watch: TargetWatch, agents: NeighbourTable, hearing: contextlib.ExitStack) -> None:
        """Sample ground truth every dk of sim time until ``duration`` of mission time; on the way, record (and with
        --restart-agents restart) every process that dies, print progress and watch the start-up. ``hearing``: the
        subscription to the agents' states, closed once the target started unless a restarted agent may have to
        be seen rejoin (--restart-agents): fly needs them for the start-up only, and they are every agent's
        state at 1/dk (N / dk samples per second through the router into this process)."""
        dk = self.mission.dk
        rec = self.rec
        rec.wall0 = time.monotonic()
        t_next = 0.0
        sim0: float | None = None  # sim time at the first truth sample: the start-up's own clock
        last_print = 0.0
        poll = min(0.01, dk / self.speed / 4)
        while True:
            time.sleep(poll)
            now = time.monotonic()
            if fleet.dead():
                self.recovery.on_sitl_death(fleet, rec.t0)
                rec.since_restart = len(rec.ts)
                continue
            t, rows, _spawn = fleet.truth()
            sim0 = t if sim0 is None else sim0
            for c in self.crew.deaths():
                self.recovery.on_death(c, t, rows, rec.t0)
            if self._hearing_agents:
                self.recovery.check_rejoined(agents, rec.t0)
            if rec.t0 is None:
                tgt = watch.latest()
                if tgt is not None and tgt.started:
                    rec.t0, rec.started_wall = sim_of(tgt.t0, self.utc_start), now  # team clock (UTC) -> sim time
                    if not (self.restart_agents or self.restart_sitl):
                        hearing.close()
                        self._hearing_agents = False
                    if self.console is not None:
                        self.console.finish("start-up")
                    self._say(f"  target started at sim t={rec.t0:.1f} s (take-off and offboard took "
                              f"{now - rec.wall0:.0f} s wall)")  # fmt: skip
                else:
                    self._watch_start(now - rec.wall0, (t - sim0) / self.speed, rows, agents)
            else:
                self._follow_t0(watch.latest())
            if t >= t_next:
                st = VehicleState(rows)
                rec.t0s.append(np.nan if rec.t0 is None else rec.t0)
                rec.ts.append(t)
                rec.walls.append(time.time())
                rec.xs.append(st.x.copy())
                rec.Rs.append(st.R.copy())
                t_next = t + dk - 1e-9 if t > t_next + dk else t_next + dk
            if rec.t0 is not None and t - rec.t0 >= self.duration:
                rec.crashes = fleet.crashes()
                break
            if self.progress and now - last_print >= 1.0:
                last_print = now
                assert self.console is not None
                show_progress(self.console, self.mission, self.duration, rec.ts[-1] if rec.ts else t, rec.t0,
                              rec.xs, agents.present(), self._hearing_agents, rec.wall0, rec.started_wall)  # fmt: skip

    def _follow_t0(self, tgt: Any) -> None:
        """The target moves its start with its clock when that clock jumps (its vehicle's UTC came late, or after
        the vehicle rebooted: apps/target.py); the mission time of the samples from then on follows it."""
        if tgt is None or not tgt.started or self.rec.t0 is None:
            return
        t0 = sim_of(tgt.t0, self.utc_start)
        if abs(t0 - self.rec.t0) > 1e-6:
            self._say(f"  the target moved its start by {t0 - self.rec.t0:+.3f} s (its clock jumped)")
            self.rec.move_t0(t0)

    def _watch_start(self, waited: float, sim_waited: float, rows: np.ndarray, agents: NeighbourTable) -> None:
        """While the target waits for its agents: name the cameras not READY (after HOLDUP_AFTER_S of wall time,
        then every HOLDUP_EVERY_S), and fail with them named once the start-up timeout expires (``startup_over``:
        simulation time over the speed, so a fleet slowed by a loaded machine gets the vehicle time it needs)."""
        due = waited >= HOLDUP_AFTER_S and waited - self._holdup_said >= HOLDUP_EVERY_S
        over = startup_over(waited, sim_waited, self.startup_timeout)
        if not due and not over:
            return
        st = VehicleState(rows)
        waiting = holdups(self.mission.formation.cameras, agents.present(), st.x, st.v, self.agent_logs)
        if over:
            raise RuntimeError(f"the target did not start within {self.startup_timeout:g} s (sim "
                               f"{sim_waited * self.speed:.0f} s, wall {waited:.0f} s): {describe(waiting)}; see "
                               f"{self.out / 'logs'}")  # fmt: skip
        self._holdup_said = waited
        self._say(*holdup_lines(waited, waiting))

    def _finish(self) -> dict[str, Any]:
        """metrics.json and truth.npz (atomically), then the plots; of whatever was recorded."""
        m, rec = self.mission, self.rec
        for problem in ls.vehicles_after(self.losses, self.out / "tlogs", rec.xs[-1] if rec.xs else None,
                                         rec.mission_t, rec.walls[-1] if rec.walls else float("inf")):  # fmt: skip
            self._say(f"  {problem}")
        extra: dict[str, Any] = {
            "completed": self.completed, "reason": self.reason, "exit": self.exit.name, "exit_code": int(self.exit),
            "losses": [loss.as_dict() for loss in self.losses], "restart_agents": self.restart_agents,
            "speed": self.speed, "setpoint": self.setpoint, "accel_lead_s": self.accel_lead, "origin": self.origin,
            "wall_s": round(time.monotonic() - rec.wall0, 2), "target_t0_sim_s": rec.t0, "exit_codes": self._codes,
            "process_cpu_s": self.cpu, "autopilot": self.flavours, "signed": self.signing is not None,
            "world": mx.world_summary(m.world), "setpoint_repeat_s": self.setpoint_repeat_s,
            "signature_rejected_frames": outputs.rejected_frames(self.out / "logs" / "sitl.log"),
        }  # fmt: skip
        n = m.formation.cameras
        t_all = np.array(rec.ts)
        x_all = np.array(rec.xs).reshape(-1, n, 3)
        R_all = np.array(rec.Rs).reshape(-1, n, 3, 3)  # noqa: N806
        t0s = np.array(rec.t0s)  # the target's start when each sample was taken (it moves with the target's clock)
        keep = ~np.isnan(t0s) & (t_all >= np.nan_to_num(t0s, nan=np.inf))
        if not keep.any():  # the mission never started: the take-off part of the truth, in sim time
            metrics: dict[str, Any] = {"mission": m.name, "cameras": n, "started": False, "samples": len(t_all)}
            metrics |= extra
            outputs.write_json(self.out / "metrics.json", metrics)
            outputs.save_npz(self.out / "truth.npz", t_sim=t_all, x=x_all, R=R_all)
            self._say(f"  no mission flown ({self.reason}); outputs in {self.out}")
            return metrics
        t, x, R = t_all[keep] - t0s[keep], x_all[keep], R_all[keep]  # noqa: N806
        s = mx.series(m, t, x, R)
        mission_wall = time.monotonic() - (rec.started_wall or rec.wall0)
        extra["real_time_factor"] = round(float(t[-1]) / max(mission_wall, 1e-9), 3)
        metrics = mx.summarize(m, s, x, extra, crashes=rec.crashes)
        metrics["started"] = True
        metrics |= ls.over_flying(metrics, n, self._lost_at_end)
        metrics["traffic"] = mx.traffic_passes(self.losses, t, x, m.collision_distance_m, rec.t0 or 0.0)
        metrics["traffic"]["bridge"] = None if self.traffic is None else self.traffic.stats.as_dict()
        outputs.write_json(self.out / "metrics.json", metrics)
        outputs.save_npz(self.out / "truth.npz", t=t, x=x, R=R, goal_error=s.goal_error, views=s.views,
                         mission=str(m.path.resolve()))  # fmt: skip
        plot_all(s, self.out, m.name, m.epsilon_m)
        draw_flight(Flight(m, t, x, R, s.views, label=m.name), self.out)  # trajectories.png, flight.gif (replay)
        if self.console is not None:
            self.console.table(f"fly {m.name}", summary_rows(metrics, str(self.out)))
        return metrics
