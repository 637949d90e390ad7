"""The ``fly`` orchestration: ports, children, the zenoh router, ground-truth recording, progress, outputs."""

from __future__ import annotations

import json
import random
import time
from pathlib import Path
from typing import Any

import numpy as np

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.mavlink.addressing import BLOCK_SIZE
from flycam_sitl.adapters.ports import free_address_plan
from flycam_sitl.adapters.zenoh_bus import keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.apps.mission_run import metrics as mx
from flycam_sitl.apps.mission_run.children import Child, cpu_seconds
from flycam_sitl.apps.mission_run.plots import plot_all
from flycam_sitl.core.state import VehicleState


class Runner:
    def __init__(self, mission: Mission, out: Path, duration: float, speed: float = 1.0,
                 startup_timeout: float = 120.0, progress: bool = True, setpoint: str = "va",
                 accel_lead: float = 0.2, agent_hosts: int = 0) -> None:  # fmt: skip
        self.mission = mission
        self.out = out
        self.duration = duration
        self.speed = speed
        self.startup_timeout = startup_timeout
        self.progress = progress
        self.setpoint = setpoint
        self.accel_lead = accel_lead
        self.agent_hosts = agent_hosts  # 0: one agent process per drone; K: the agents in K hosts (docs/agent.md)
        self.children: list[Child] = []
        self.fleet: Any = None
        self.cpu: dict[str, float] = {}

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
            self.children.append(Child("target", [
                "target", "--mission", mpath, "--zenoh", str(zfile), "--fleet", fleet_name,
                "--clock", f"mavlink:udpin:127.0.0.1:{gcs}", "--wait-agents", str(n)], out / "logs" / "target.log"))
            # one agent process per drone, or (agent_hosts = K) K multi-agent hosts of contiguous id ranges
            groups = ([[i] for i in range(n)] if self.agent_hosts <= 0 else
                      [g for g in np.array_split(np.arange(n), min(self.agent_hosts, n)) if len(g)])  # fmt: skip
            for g in groups:
                a, b = int(g[0]), int(g[-1])
                name, log_name = (f"agent{a}", f"agent_{a}") if len(g) == 1 else (f"agents{a}-{b}", f"agents_{a}-{b}")
                origin = ";".join(",".join(repr(float(v)) for v in spawn[i]) for i in g)
                self.children.append(Child(name, [
                    "agent", "--id", str(a) if len(g) == 1 else f"{a}-{b}",
                    "--mavlink", f"udpin:127.0.0.1:{cfg.address(a).api_port}" if len(g) == 1 else
                    f"udpin:127.0.0.1:{{{base}+p(i)}}",
                    "--sysid", str(cfg.address(a).sysid) if len(g) == 1 else f"{{{plan.sysid_base}+i%{BLOCK_SIZE}}}",
                    "--mission", mpath, "--zenoh", str(zfile), "--fleet", fleet_name, f"--local-origin={origin}",
                    "--duration", repr(self.duration + 5.0), "--setpoint", self.setpoint,
                    "--accel-lead", repr(self.accel_lead),
                    "--takeoff-alt", ",".join(repr(float(-start[i, 2])) for i in g)],
                    out / "logs" / f"{log_name}.log"))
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

    def _record(self, fleet: Any, watch: TargetWatch, agents: NeighbourTable) -> dict[str, Any]:
        from flycam_sitl.adapters.zenoh_bus import codec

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
                elif now - wall0 > self.startup_timeout:
                    ready = [s.agent_id for s in agents.present() if s.flags & codec.FLAG_READY]
                    raise RuntimeError(f"the target did not start within {self.startup_timeout:g} s "
                                       f"(agents ready: {ready}); see {self.out / 'logs'}")  # fmt: skip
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
        return {"t": np.array(ts), "x": np.array(xs), "R": np.array(Rs), "t0": t0, "wall_s": time.monotonic() - wall0,
                "mission_wall_s": time.monotonic() - (started_wall or wall0)}  # fmt: skip

    def _progress(self, t: float, t0: float | None, xs: list[np.ndarray], agents: NeighbourTable, wall0: float,
                  started_wall: float | None) -> None:  # fmt: skip
        from flycam_sitl.adapters.zenoh_bus import codec

        m = self.mission
        present = agents.present()
        ready = sum(1 for s in present if s.flags & codec.FLAG_READY)
        if t0 is None:
            alt = -np.array(xs[-1])[:, 2] if xs else np.zeros(0)
            self._say(f"  t={t:6.2f} s  start-up: {ready}/{m.formation.cameras} agents ready, altitudes "
                      f"{np.round(alt, 1).tolist()}")  # fmt: skip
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
        metrics = mx.summarize(m, s, x, extra)
        (self.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        np.savez_compressed(self.out / "truth.npz", t=t, x=x, R=R, goal_error=s.goal_error, views=s.views)
        plot_all(s, self.out, m.name, m.epsilon_m)
        self._say(f"  formation reached: {metrics['formation_reached']}  time to formation "
                  f"{metrics['time_to_formation_s']}  min separation {metrics['min_separation_m']:.2f} m  "
                  f"collisions {len(metrics['collisions'])}  views {np.round(metrics['mean_vertices_in_view'], 2)}")
        return metrics
