"""Zenoh traffic, latency and CPU per agent against the team size N, with states by spatial cell, at 25 Hz.

The agents hover in a lattice (``--spacing`` m apart, 2 layers) and each does per tick exactly what ``flycam-sitl
agent`` does minus MAVLink: read its NeighbourTable (fed by the cells within rho of it, adapters/zenoh_bus/cells.py),
derive L_ij, run the formation law, encode and publish its AgentState in its cell. The state's time field carries
the publisher's CLOCK_MONOTONIC (system-wide on Linux), so every subscriber measures the publish-to-callback latency.
Figures per team: messages received per agent per second (flat once N exceeds the agents in an agent's cells: the
point of the cells; the flat layout of before received (N - 1) x rate), the neighbours within rho, the delivery of
their samples, CPU per agent = process CPU time (all threads) / wall time / agents of the process.

Hosted mode (default, what ``flycam-sitl agent --id A-B`` does): the agents spread over K processes (``--hosts``),
each ONE zenoh session subscribing the union of its agents' cells and fanning each cell out to the agents needing it
(apps/agent/shared_bus.py), one loop ticking all its agents (apps/agent/host_loop.py), the law of a tick in one
batched call (apps/agent/host_batch.py).
``--hosts 0``: one process (session) per agent.

Optionally (``--mission``) flies ``fly mission/fc12_straight.toml --speed 1`` and reports its real-time factor,
and (``--fly M1,M2``) flies those missions by the full stack with ``--agent-hosts`` = ``--hosts``: real-time
factor, formation, collisions, final error and the CPU per camera of the agents, the SITL and the target (% of a
core: CPU time over simulated time, take-off included).

    python benchmarks/agents.py [--agents 6,12,24,48,100] [--hosts 2] [--spacing 7.5] [--rate 25] [--seconds 6]
                                [--mission] [--fly mission/lattice48_straight.toml,mission/lattice100_straight.toml]

Last line: one JSON object, with the calibration of benchmarks/calibration.py (pure-Python loop basis, measured
before and after) and the CPU per agent of every team in calibration units.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from calibration import Basis, Calibration, normalised
from progress import steps

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc12_straight.toml"


def positions(n: int, spacing: float) -> np.ndarray:
    """(n, 3) hover positions: 2 layers (7 m and 7 m + spacing) of rows of up to 8 columns, ``spacing`` apart."""
    per_layer = (n + 1) // 2
    cols = min(8, per_layer)
    out = []
    for i in range(n):
        layer, k = divmod(i, per_layer)
        row, col = divmod(k, cols)
        out.append([row * spacing, col * spacing, -7.0 - layer * spacing])
    return np.array(out, dtype=np.float64)


def _setup(agent_id: int, n: int, spacing: float) -> dict[str, object]:
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.zenoh_bus import codec

    mission = load_mission(MISSION)
    x = positions(n, spacing)[agent_id]
    return {
        "law": mission.law,
        "offset": (x - np.array([0.0, 0.0, 0.0]))[None],  # the slot where it hovers (target at the origin)
        "rng": np.random.default_rng(agent_id),
        "x": x,
        "tgt": codec.TargetState(t=0.0, x=np.zeros(3), v=np.zeros(3), a=np.zeros(3),
                                 q=np.array([1.0, 0, 0, 0]), omega=np.zeros(3), size=np.array([4.0, 2.0, 1.5])),
    }


class Counter:
    """Samples an agent's table accepted, and those from neighbours within rho, with their latencies."""

    def __init__(self, x: np.ndarray, rho: float) -> None:
        self.x, self.rho = x, rho
        self.received = 0
        self.in_rho = 0
        self.lat: list[float] = []

    def add(self, state: object) -> None:
        self.lat.append(time.monotonic() - state.t)  # type: ignore[attr-defined]
        self.received += 1
        self.in_rho += bool(np.linalg.norm(state.x - self.x) <= self.rho)  # type: ignore[attr-defined]

    def reset(self) -> None:
        self.received = self.in_rho = 0
        self.lat.clear()


def _law_input(c: dict[str, object], table: object, now: float) -> object:
    """What an agent's tick prepares for the law (the agent's Setpoints.law_input minus MAVLink)."""
    from flycam_sitl.apps.agent.sensing import relative_neighbours, target_at
    from flycam_sitl.core.formation import goal_kinematics
    from flycam_sitl.core.formation_batch import LawInput

    law, offset, rng, x, tgt = c["law"], c["offset"], c["rng"], c["x"], c["tgt"]
    others = table.present()  # type: ignore[attr-defined]
    nb = relative_neighbours(now, x, np.zeros(3), others, law.rho, 0.0, rng)  # type: ignore[arg-type, attr-defined]
    ts = target_at(tgt, 0.0)  # type: ignore[arg-type]
    return LawInput(now, 0.0, x[None, None], np.zeros((1, 1, 3)), np.eye(3)[None, None],  # type: ignore[index]
                    goal_kinematics(ts, offset), nb, ts.heading)  # type: ignore[arg-type]  # fmt: skip


def _grid(start_at: float, seconds: float, rate: float) -> Iterator[float]:
    """The tick instants from ``start_at`` for 1 + ``seconds`` s on one grid (the fleet sends all vehicles'
    telemetry of a frame together), sleeping until each."""
    period, t_next, end = 1.0 / rate, start_at, start_at + 1.0 + seconds
    while True:
        now = time.monotonic()
        if now >= end:
            return
        if now < t_next:
            time.sleep(t_next - now)
            continue
        t_next += period
        yield now


def _publish(agent_id: int, x: object, seq: int, pub: object) -> None:
    from flycam_sitl.adapters.zenoh_bus import codec

    state = codec.AgentState(agent_id, time.monotonic(), x, np.zeros(3), seq=seq)  # type: ignore[arg-type]
    pub.put(codec.encode_agent(state), state.x)  # type: ignore[attr-defined]


def _ticks(agent_id: int, n: int, spacing: float, table: object, pub: object, rate: float, start_at: float,
           seconds: float) -> int:
    """A stand-alone agent's ticks minus MAVLink from ``start_at`` for 1 + ``seconds`` s; returns the states sent."""
    from flycam_sitl.core.formation import formation_command

    c = _setup(agent_id, n, spacing)
    law = c["law"]
    while time.monotonic() < start_at:
        time.sleep(0.01)
    seq = 0
    for now in _grid(start_at, seconds, rate):
        inp = _law_input(c, table, now)
        formation_command(inp.t, inp.x, inp.v, inp.R, inp.goals, inp.neighbours, inp.target_heading, law)  # type: ignore[attr-defined, arg-type]
        seq += 1
        _publish(agent_id, c["x"], seq, pub)
    return seq


def _host_ticks(setups: dict[int, dict[str, object]], feeds: object, pubs: dict[int, object], rate: float,
                start_at: float, seconds: float, batch: list[int]) -> int:
    """A host's ticks minus MAVLink on its ONE loop (apps/agent/host_loop.py): every agent's law input, the law of
    all of them in one batched call, every agent's state; ``batch`` gets the rows per call. Returns states sent."""
    from flycam_sitl.core.formation_batch import formation_rows

    law = next(iter(setups.values()))["law"]
    seq = 0
    for now in _grid(start_at, seconds, rate):
        inputs = [_law_input(c, feeds.table(i), now) for i, c in setups.items()]  # type: ignore[attr-defined]
        formation_rows(inputs, law)  # type: ignore[arg-type]
        batch.append(len(inputs))
        seq += 1
        for i, c in setups.items():
            _publish(i, c["x"], seq, pubs[i])
    return seq * len(setups)


def _wait_start(start: object) -> float:
    while start.value == 0.0:  # type: ignore[attr-defined]
        time.sleep(0.01)
    return float(start.value)  # type: ignore[attr-defined]


def _agent(agent_id: int, n: int, spacing: float, router: str, rate: float, seconds: float, start: object,
           q: mp.Queue) -> None:
    """One agent per process: its own session, subscribed to the cells within rho of it (a stand-alone agent)."""
    import zenoh

    from flycam_sitl.adapters.zenoh_bus import session
    from flycam_sitl.adapters.zenoh_bus.cells import CellPublisher
    from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable

    fleet = "bench"
    c = _setup(agent_id, n, spacing)
    rho = c["law"].rho  # type: ignore[attr-defined]
    count = Counter(c["x"], rho)  # type: ignore[arg-type]
    table = NeighbourTable(own_id=agent_id, stale_after_s=0.5)
    offer = table.offer

    def counting_offer(key: str, payload: bytes) -> object:
        state = offer(key, payload)
        if state is not None:
            count.add(state)
        return state

    table.offer = counting_offer  # type: ignore[assignment, method-assign]
    with zenoh.open(session.client_config(router)) as z, table.attached(z, fleet, near=c["x"], rho=rho), \
            CellPublisher(z, fleet, agent_id, rho) as pub:  # type: ignore[arg-type]  # fmt: skip
        q.put({"ready": agent_id, "cells": len(table.heard_cells)})
        start_at = _wait_start(start)
        threading.Timer(max(0.0, start_at + 1.0 - time.monotonic()), count.reset).start()
        seq = _ticks(agent_id, n, spacing, table, pub, rate, start_at, seconds)
        cpu = time.process_time()
    q.put({"ids": [agent_id], "rho": rho, "lat": count.lat, "cpu_s": cpu, "sent": seq, "rejected": table.rejected,
           "received": count.received, "in_rho": count.in_rho, "cells": len(table.heard_cells)})


def _host(ids: list[int], n: int, spacing: float, router: str, rate: float, seconds: float, start: object,
          q: mp.Queue) -> None:
    """Several agents in one process on ONE session (``flycam-sitl agent --id A-B``): the cells they need, fanned
    out to their tables, one loop ticking them all, the law of a tick in one batched call."""
    import zenoh

    from flycam_sitl.adapters.zenoh_bus import session
    from flycam_sitl.adapters.zenoh_bus.cells import CellPublisher
    from flycam_sitl.apps.agent.shared_bus import SharedFeeds

    fleet = "bench"
    setups = {i: _setup(i, n, spacing) for i in ids}
    law = setups[ids[0]]["law"]
    counts = {i: Counter(setups[i]["x"], law.rho) for i in ids}  # type: ignore[arg-type, attr-defined]
    feeds = SharedFeeds(ids, rho=law.rho, stale_after_s=0.5)  # type: ignore[attr-defined]
    feeds.on_delivery = lambda reader, state: counts[reader].add(state)
    rows: list[int] = []
    with zenoh.open(session.client_config(router)) as z, feeds.attached(z, fleet):
        pubs = {i: CellPublisher(z, fleet, i, law.rho) for i in ids}  # type: ignore[attr-defined]
        for i in ids:
            feeds.follow(i, setups[i]["x"])  # type: ignore[arg-type]
        q.put({"ready": ids})
        start_at = _wait_start(start)
        out: dict[str, float] = {}

        def measure() -> None:  # from 1 s after the start: CPU and counts of the measured seconds
            out["cpu0"], out["calls0"] = time.process_time(), len(rows)
            for cnt in counts.values():
                cnt.reset()

        threading.Timer(max(0.0, start_at + 1.0 - time.monotonic()), measure).start()
        sent = _host_ticks(setups, feeds, pubs, rate, start_at, seconds, rows)
        cpu = time.process_time() - out["cpu0"]
        for p in pubs.values():
            p.close()
    measured = rows[int(out["calls0"]):]
    rejected = sum(t.rejected for t in feeds.tables.values())
    q.put({"ids": ids, "rho": law.rho, "lat": [v for c in counts.values() for v in c.lat], "cpu_s": cpu,  # type: ignore[attr-defined]
           "sent": sent, "rejected": rejected, "received": sum(c.received for c in counts.values()),
           "in_rho": sum(c.in_rho for c in counts.values()),
           "law_rows_per_call": float(np.mean(measured)) if measured else 0.0,
           "cells": len(feeds._subs.cells) if feeds._subs else 0})


def _chunks(n: int, hosts: int) -> list[list[int]]:
    """Agents 0..n-1 spread over ``hosts`` processes as evenly as possible (contiguous id ranges)."""
    bounds = np.linspace(0, n, hosts + 1).round().astype(int)
    return [list(range(a, b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def _neighbours_in_rho(n: int, spacing: float, rho: float) -> float:
    x = positions(n, spacing)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    return float(np.mean(np.sum(d <= rho, axis=1) - 1))


def in_cells_per_agent(n: int, spacing: float, rho: float) -> float:
    """Mean number of other agents in the cells an agent hears (what it should receive, times the rate)."""
    from flycam_sitl.adapters.zenoh_bus import keys
    from flycam_sitl.adapters.zenoh_bus.cells import wanted_cells

    x = positions(n, spacing)
    cells = [keys.cell_of(p, rho) for p in x]
    total = 0
    for i in range(n):
        heard = wanted_cells(x[i], rho, rho)
        total += sum(1 for j in range(n) if j != i and cells[j] in heard)
    return total / n


def run_team(n: int, rate: float, seconds: float, hosts: int, spacing: float) -> dict[str, object]:
    """``hosts`` = 0: one process (session) per agent; K > 0: the agents spread over K host processes."""
    import zenoh

    from flycam_sitl.adapters.zenoh_bus import session

    ctx = mp.get_context("spawn")
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    q: mp.Queue = ctx.Queue()
    start = ctx.Value("d", 0.0)
    if hosts > 0:
        procs = [ctx.Process(target=_host, args=(g, n, spacing, router, rate, seconds, start, q))
                 for g in _chunks(n, hosts)]  # fmt: skip
    else:
        procs = [ctx.Process(target=_agent, args=(i, n, spacing, router, rate, seconds, start, q)) for i in range(n)]
    for p in procs:  # spawned before this process opens its router session
        p.start()
    with zenoh.open(session.router_config(router)):
        for _ in procs:  # every agent connected and subscribed
            q.get(timeout=180)
        start_at = time.monotonic() + 1.0  # then all start together (plus one second of warm-up inside)
        start.value = start_at
        while time.monotonic() < start_at + 1.0:
            time.sleep(0.05)
        cpu0, w0 = time.process_time(), time.monotonic()
        results = [q.get(timeout=start_at + seconds + 120 - time.monotonic()) for _ in procs]
        router_cpu = (time.process_time() - cpu0) / (time.monotonic() - w0)
    for p in procs:
        p.join(10)
    lat = np.concatenate([np.asarray(r["lat"]) for r in results]) * 1e3
    if hosts == 0:  # a process's CPU time includes its start-up: take the whole run's time over the whole run
        cpu_agent = float(np.mean([r["cpu_s"] for r in results])) / (seconds + 3.0)
    else:
        cpu_agent = float(sum(r["cpu_s"] for r in results)) / seconds / n
    nb = _neighbours_in_rho(n, spacing, float(results[0]["rho"]))
    received = sum(int(r["received"]) for r in results)
    in_rho = sum(int(r["in_rho"]) for r in results)
    return {
        "agents": n,
        "mode": f"{len(procs)} hosts" if hosts > 0 else "process per agent",
        "processes": len(procs),
        "rate_hz": rate,
        "spacing_m": spacing,
        "neighbours_in_rho": round(nb, 2),
        "received_per_agent_hz": round(received / n / seconds, 1),
        # what the cells should deliver: the agents in an agent's cells x rate (flat once the team outgrows them)
        "expected_per_agent_hz": round(in_cells_per_agent(n, spacing, float(results[0]["rho"])) * rate, 1),
        "flat_layout_per_agent_hz": round((n - 1) * rate, 1),  # what every agent received before the cells
        "delivery_in_rho": round(in_rho / (n * nb * rate * seconds), 3) if nb else None,
        "latency_ms_p50": round(float(np.percentile(lat, 50)), 3) if lat.size else None,
        "latency_ms_p99": round(float(np.percentile(lat, 99)), 3) if lat.size else None,
        "cpu_per_agent_pct": round(100 * cpu_agent, 2),
        "router_cpu_pct": round(100 * router_cpu, 2),
        "law_rows_per_call": round(float(np.mean([r.get("law_rows_per_call", 1.0) for r in results])), 2),
        "rejected": int(sum(r["rejected"] for r in results)),
    }


def run_mission(mission: Path = MISSION, agent_hosts: int = 0) -> dict[str, object]:
    """Fly ``mission`` with the full stack (``fly --agent-hosts K``) and report its figures, with the CPU of each
    part per camera and per second of simulated time (process_cpu_s of metrics.json over take-off and mission)."""
    with tempfile.TemporaryDirectory() as d:
        t = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "flycam_sitl", "fly", str(mission), "--out", d, "--speed", "1",
                            "--agent-hosts", str(agent_hosts), "--quiet"], capture_output=True, text=True,
                           timeout=900)  # fmt: skip
        m = json.loads((Path(d) / "metrics.json").read_text()) if (Path(d) / "metrics.json").exists() else {}
    wall = round(time.monotonic() - t, 1)
    if r.returncode != 0 or not m.get("started"):
        return {"mission": mission.stem, "agent_hosts": agent_hosts, "error": r.stderr[-500:], "wall_s": wall}
    n, cpu = int(m["cameras"]), m["process_cpu_s"]
    sim_s = float(m["target_t0_sim_s"] or 0.0) + float(m["duration_s"])
    agents = sum(v for k, v in cpu.items() if k.startswith("agent"))
    per_cam = {"agents": agents / n, "sitl": cpu.get("sitl", 0.0) / n, "target": cpu.get("target", 0.0) / n,
               "fly": cpu.get("fly", 0.0) / n}  # fly: the zenoh router, the truth sampling, the progress
    return {"mission": m["mission"], "cameras": n, "agent_hosts": agent_hosts,
            "real_time_factor": m["real_time_factor"], "wall_s": wall, "formation_reached": m["formation_reached"],
            "collisions": len(m["collisions"]), "min_separation_m": round(m["min_separation_m"], 3),
            "final_goal_error_max_mm": round(1e3 * max(m["final_goal_error_m"]), 3),
            # % of a core per camera while flying: each part's CPU time over the simulated time, per camera
            "cpu_per_camera_pct": {k: round(100 * v / sim_s, 2) for k, v in per_cam.items()} |
                                  {"total": round(100 * sum(per_cam.values()) / sim_s, 2)}}  # fmt: skip


def _cpu_shares(teams: list[dict[str, object]]) -> dict[str, float]:
    """CPU per agent (fraction of a core) of every team, keyed ``cpu_per_agent_<N>_<processes>proc``."""
    return {f"cpu_per_agent_{t['agents']}_{t['processes']}proc": float(t["cpu_per_agent_pct"]) / 100.0  # type: ignore[arg-type]
            for t in teams}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="6,12,24,48,100")
    ap.add_argument("--hosts", type=int, default=2, help="K host processes per team (0: one process per agent)")
    ap.add_argument("--spacing", type=float, default=7.5, help="lattice spacing (m)")
    ap.add_argument("--rate", type=float, default=25.0)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--mission", action="store_true", help="also fly fc12_straight at --speed 1")
    ap.add_argument("--fly", default="", metavar="MISSION,...",
                    help="also fly these missions by the full stack with --agent-hosts --hosts (e.g. "
                         "mission/lattice48_straight.toml,mission/lattice100_straight.toml): RTF, formation, "
                         "collisions, final error, CPU per camera")
    args = ap.parse_args()
    cal = Calibration.measure()
    print(cal.line(), file=sys.stderr, flush=True)
    teams = []
    for n in steps([int(v) for v in args.agents.split(",")], "agents", "N = "):
        res = run_team(n, args.rate, args.seconds, args.hosts, args.spacing)
        print(json.dumps(res), flush=True)
        teams.append(res)
    out: dict[str, object] = {"benchmark": "agents", "cpus": os.cpu_count(), "teams": teams}
    out["summary"] = {f"N={t['agents']}": {k: t[k] for k in ("received_per_agent_hz", "expected_per_agent_hz",
                                                            "flat_layout_per_agent_hz",
                                                            "neighbours_in_rho", "delivery_in_rho",
                                                            "cpu_per_agent_pct", "latency_ms_p99")}
                      for t in teams}  # fmt: skip
    if args.mission:
        mission = run_mission()
        print(json.dumps(mission), flush=True)
        out["fc12_mission"] = mission
    flown = [run_mission(Path(f), args.hosts) for f in args.fly.split(",") if f]
    for f in flown:
        print(json.dumps(f), flush=True)
    if flown:
        out["fly"] = flown
    cal = cal.again()
    print(cal.line(), file=sys.stderr)
    out.update(normalised(cal, Basis.PYTHON, shares=_cpu_shares(teams)))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
