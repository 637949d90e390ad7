"""Zenoh neighbour-state latency and CPU per agent for teams of 6, 12 and 24 agents at 25 Hz.

Each agent is its own process (multiprocessing 'spawn'), a zenoh client of one router (hosted by this process,
tcp/127.0.0.1, multicast off), and does per tick exactly what ``flycam-sitl agent`` does minus MAVLink: read the
NeighbourTable, derive L_ij, run core.formation.formation_command, encode and publish its AgentState. The state's
time field carries the publisher's CLOCK_MONOTONIC (system-wide on Linux), so every subscriber measures the
publish-to-callback latency of every neighbour sample. CPU per agent = process CPU time (all threads) / wall time.

Optionally (--mission, default on) flies ``fly mission/fc12_straight.toml --speed 1`` and reports its real-time
factor: the bar is the 12-camera mission in real time on the 2-core machine.

Hosted mode (what ``flycam-sitl agent --id A-B`` does): the agents spread over K processes, each ONE zenoh session
whose one subscription is fanned out to its agents' own neighbour tables (apps/agent/shared_bus.py), one thread per
agent. By default the one-process-per-agent teams 6, 12, 24 run first, then 24 agents on 2 hosts (``--hosted``);
``--hosts K`` runs the ``--agents`` teams hosted instead. CPU per agent of a host = host CPU / its agents. Latency
of a hosted sample is taken when the fan-out hands it to each table (samples between agents of one host included).

    python benchmarks/agents.py [--agents 6,12,24] [--hosts K] [--hosted 24x2,...|none] [--rate 25] [--seconds 8]
                                [--no-mission]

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
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from calibration import Basis, Calibration, normalised

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc12_straight.toml"


def _setup(agent_id: int, n: int) -> dict[str, object]:
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.zenoh_bus import codec

    mission = load_mission(MISSION)
    ang = 2 * np.pi * agent_id / n
    return {
        "law": mission.law,
        "offset": mission.formation.offsets()[agent_id % mission.formation.cameras][None],
        "rng": np.random.default_rng(agent_id),
        "x": np.array([12 * np.cos(ang), 12 * np.sin(ang), -7.0]),
        "tgt": codec.TargetState(t=0.0, x=np.zeros(3), v=np.array([2.0, 0, 0]), a=np.zeros(3),
                                 q=np.array([1.0, 0, 0, 0]), omega=np.zeros(3), size=np.array([4.0, 2.0, 1.5])),
    }


def _ticks(agent_id: int, n: int, table: object, pub: object, rate: float, start_at: float, seconds: float,
           on_measure: Callable[[], None] | None = None) -> int:
    """An agent's ticks minus MAVLink from ``start_at`` for 1 + ``seconds`` s (``on_measure`` is called once after
    the first second of warm-up); returns the number of states sent."""
    from flycam_sitl.adapters.zenoh_bus import codec
    from flycam_sitl.apps.agent.sensing import relative_neighbours, target_at
    from flycam_sitl.core.formation import formation_command, goal_kinematics

    c = _setup(agent_id, n)
    law, offset, rng, x, tgt = c["law"], c["offset"], c["rng"], c["x"], c["tgt"]
    period = 1.0 / rate
    while time.monotonic() < start_at:
        time.sleep(0.01)
    t_next = time.monotonic() + rng.uniform(0, period)  # type: ignore[attr-defined]
    end = start_at + 1.0 + seconds
    seq = 0
    while True:
        now = time.monotonic()
        if now >= end:
            break
        if on_measure is not None and now >= start_at + 1.0:
            on_measure()
            on_measure = None
        if now < t_next:
            time.sleep(t_next - now)
            continue
        t_next += period
        others = table.present()  # type: ignore[attr-defined]
        nb = relative_neighbours(now, x, np.zeros(3), others, law.rho, 0.0, rng)  # type: ignore[arg-type, attr-defined]
        ts = target_at(tgt, 0.0)  # type: ignore[arg-type]
        goals = goal_kinematics(ts, offset)  # type: ignore[arg-type]
        formation_command(now, x[None, None], np.zeros((1, 1, 3)), np.eye(3)[None, None], goals, nb,  # type: ignore[index]
                          ts.heading, law, t0=0.0)  # type: ignore[arg-type]  # fmt: skip
        seq += 1
        pub.put(codec.encode_agent(codec.AgentState(agent_id, time.monotonic(), x, np.zeros(3), seq=seq)))  # type: ignore[attr-defined, arg-type]
    return seq


def _wait_start(start: object) -> float:
    while start.value == 0.0:  # type: ignore[attr-defined]
        time.sleep(0.01)
    return float(start.value)  # type: ignore[attr-defined]


def _agent(agent_id: int, n: int, router: str, rate: float, seconds: float, start: object, q: mp.Queue) -> None:
    """One agent per process: its own session and subscriber (what a stand-alone ``flycam-sitl agent`` does)."""
    import zenoh

    from flycam_sitl.adapters.zenoh_bus import keys, session
    from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable

    fleet = "bench"
    lat: list[float] = []
    table = NeighbourTable(own_id=agent_id, stale_after_s=0.5)

    def on_sample(sample: zenoh.Sample) -> None:
        now = time.monotonic()
        state = table.offer(str(sample.key_expr), sample.payload.to_bytes())
        if state is not None:
            lat.append(now - state.t)

    with zenoh.open(session.client_config(router)) as z:
        token = z.liveliness().declare_token(keys.agent_alive(fleet, agent_id))
        sub = z.declare_subscriber(keys.agent_state_all(fleet), on_sample)
        pub = session.state_publisher(z, keys.agent_state(fleet, agent_id))
        q.put({"ready": agent_id})
        start_at = _wait_start(start)
        meas: dict[str, float] = {}

        def measure() -> None:  # one second of warm-up, then measure
            meas.update(cpu0=time.process_time(), wall0=time.monotonic())
            lat.clear()

        seq = _ticks(agent_id, n, table, pub, rate, start_at, seconds, measure)
        cpu = time.process_time() - meas["cpu0"]
        wall = time.monotonic() - meas["wall0"]
        sub.undeclare()
        pub.undeclare()
        token.undeclare()
    q.put({"ids": [agent_id], "lat": lat, "cpu": cpu / wall, "sent": seq, "rejected": table.rejected})


def _host(ids: list[int], n: int, router: str, rate: float, seconds: float, start: object, q: mp.Queue) -> None:
    """Several agents in one process on ONE session, one subscription fanned out to their tables (what
    ``flycam-sitl agent --id A-B`` does): one thread per agent, as the host runs them."""
    import threading

    import zenoh

    from flycam_sitl.adapters.zenoh_bus import keys, session
    from flycam_sitl.apps.agent.shared_bus import SharedFeeds

    fleet = "bench"
    lat: list[float] = []
    remote: list[float] = []  # the subset from agents of other processes (through the router)
    own = set(ids)
    feeds = SharedFeeds(ids, stale_after_s=0.5)

    def on_delivery(_reader: int, state: object) -> None:
        d = time.monotonic() - state.t  # type: ignore[attr-defined]
        lat.append(d)
        if state.agent_id not in own:  # type: ignore[attr-defined]
            remote.append(d)

    feeds.on_delivery = on_delivery  # type: ignore[assignment]
    sent: dict[int, int] = {}
    with zenoh.open(session.client_config(router)) as z, feeds.attached(z, fleet):
        tokens = [z.liveliness().declare_token(keys.agent_alive(fleet, i)) for i in ids]
        pubs = {i: session.state_publisher(z, keys.agent_state(fleet, i)) for i in ids}
        q.put({"ready": ids})
        start_at = _wait_start(start)

        def one(i: int) -> None:
            sent[i] = _ticks(i, n, feeds.table(i), pubs[i], rate, start_at, seconds)

        threads = [threading.Thread(target=one, args=(i,)) for i in ids]
        for t in threads:
            t.start()
        while time.monotonic() < start_at + 1.0:
            time.sleep(0.005)
        cpu0, wall0 = time.process_time(), time.monotonic()
        lat.clear()
        remote.clear()
        for t in threads:
            t.join()
        cpu = time.process_time() - cpu0
        wall = time.monotonic() - wall0
        for p in pubs.values():
            p.undeclare()
        for tok in tokens:
            tok.undeclare()
    rejected = sum(t.rejected for t in feeds.tables.values())
    q.put({"ids": ids, "lat": lat, "remote": remote, "cpu": cpu / wall / len(ids), "sent": sum(sent.values()),
           "rejected": rejected})


def _chunks(n: int, hosts: int) -> list[list[int]]:
    """Agents 0..n-1 spread over ``hosts`` processes as evenly as possible (contiguous id ranges)."""
    bounds = np.linspace(0, n, hosts + 1).round().astype(int)
    return [list(range(a, b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def run_team(n: int, rate: float, seconds: float, hosts: int = 0) -> dict[str, object]:
    """``hosts`` = 0: one process (session) per agent; K > 0: the agents spread over K host processes."""
    import zenoh

    from flycam_sitl.adapters.zenoh_bus import session

    ctx = mp.get_context("spawn")
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    q: mp.Queue = ctx.Queue()
    start = ctx.Value("d", 0.0)
    if hosts > 0:
        groups = _chunks(n, hosts)
        procs = [ctx.Process(target=_host, args=(g, n, router, rate, seconds, start, q)) for g in groups]
    else:
        procs = [ctx.Process(target=_agent, args=(i, n, router, rate, seconds, start, q)) for i in range(n)]
    for p in procs:  # spawned before this process opens its router session
        p.start()
    with zenoh.open(session.router_config(router)):
        for _ in procs:  # every agent connected and subscribed
            q.get(timeout=120)
        start_at = time.monotonic() + 1.0  # then all start together (plus one second of warm-up inside)
        start.value = start_at
        while time.monotonic() < start_at + 1.0:
            time.sleep(0.05)
        cpu0, w0 = time.process_time(), time.monotonic()
        results = [q.get(timeout=start_at + seconds + 60 - time.monotonic()) for _ in procs]
        router_cpu = (time.process_time() - cpu0) / (time.monotonic() - w0)
    for p in procs:
        p.join(10)
    lat = np.concatenate([np.asarray(r["lat"]) for r in results]) * 1e3
    expected = n * (n - 1) * rate * seconds
    weights = [len(r["ids"]) for r in results]
    remote = np.concatenate([np.asarray(r.get("remote", r["lat"])) for r in results]) * 1e3
    return {
        "agents": n,
        "mode": f"{len(procs)} hosts" if hosts > 0 else "process per agent",
        "processes": len(procs),
        "rate_hz": rate,
        "samples": int(lat.size),
        "delivery": round(float(lat.size / expected), 4) if expected else None,
        "latency_ms_p50": round(float(np.percentile(lat, 50)), 3) if lat.size else None,
        "latency_ms_p99": round(float(np.percentile(lat, 99)), 3) if lat.size else None,
        "latency_ms_max": round(float(lat.max()), 3) if lat.size else None,
        # samples between processes only (hosted: without those between agents of one host)
        "remote_latency_ms_p50": round(float(np.percentile(remote, 50)), 3) if remote.size else None,
        "remote_latency_ms_p99": round(float(np.percentile(remote, 99)), 3) if remote.size else None,
        "cpu_per_agent_pct": round(100 * float(np.average([r["cpu"] for r in results], weights=weights)), 2),
        "cpu_per_process_pct": round(100 * float(np.mean([r["cpu"] * w for r, w in zip(results, weights,
                                                                                          strict=True)])), 2),
        "router_cpu_pct": round(100 * router_cpu, 2),
        "rejected": int(sum(r["rejected"] for r in results)),
    }


def run_mission() -> dict[str, object]:
    with tempfile.TemporaryDirectory() as d:
        t = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "flycam_sitl", "fly", str(MISSION), "--out", d, "--speed", "1",
                            "--quiet"], capture_output=True, text=True, timeout=600)  # fmt: skip
        if r.returncode != 0:
            return {"mission": MISSION.stem, "error": r.stderr[-500:]}
        m = json.loads((Path(d) / "metrics.json").read_text())
    wall = round(time.monotonic() - t, 1)
    return {"mission": m["mission"], "real_time_factor": m["real_time_factor"], "wall_s": wall,
            "formation_reached": m["formation_reached"], "collisions": len(m["collisions"])}  # fmt: skip


def _hosted_specs(text: str) -> list[tuple[int, int]]:
    if text.strip().lower() in ("", "none"):
        return []
    out = []
    for part in text.split(","):
        n, _, k = part.partition("x")
        out.append((int(n), int(k)))
    return out


def _cpu_shares(teams: list[dict[str, object]]) -> dict[str, float]:
    """CPU per agent (fraction of a core) of every team, keyed ``cpu_per_agent_<N>_<processes>proc``."""
    return {f"cpu_per_agent_{t['agents']}_{t['processes']}proc": float(t["cpu_per_agent_pct"]) / 100.0  # type: ignore[arg-type]
            for t in teams}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="6,12,24")
    ap.add_argument("--hosts", type=int, default=0,
                    help="run the --agents teams on K host processes each (0: one process per agent, default)")
    ap.add_argument("--hosted", default="24x2",
                    help="extra hosted teams NxK (N agents over K host processes), comma list; 'none' to skip")
    ap.add_argument("--rate", type=float, default=25.0)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--no-mission", action="store_true")
    args = ap.parse_args()
    cal = Calibration.measure()
    print(cal.line(), file=sys.stderr, flush=True)
    teams = []
    for n in (int(v) for v in args.agents.split(",")):
        res = run_team(n, args.rate, args.seconds, args.hosts)
        print(json.dumps(res), flush=True)
        teams.append(res)
    hosted = []
    for n, k in _hosted_specs(args.hosted):
        res = run_team(n, args.rate, args.seconds, k)
        print(json.dumps(res), flush=True)
        hosted.append(res)
    out: dict[str, object] = {"benchmark": "agents", "cpus": os.cpu_count(), "teams": teams, "hosted": hosted}
    worst = max((t["latency_ms_p99"] or 1e9) for t in teams)  # type: ignore[operator]
    out["p99_ms_worst"] = worst
    out["p99_bar_ms"] = 10.0
    out["p99_ok"] = worst <= 10.0
    small = [t["latency_ms_p99"] for t in teams if int(t["agents"]) <= 12]  # type: ignore[call-overload]
    out["p99_ok_up_to_12_agents"] = bool(small) and max(v or 1e9 for v in small) <= 10.0  # type: ignore[operator]
    if hosted:
        out["hosted_p99_ms_worst"] = max((t["latency_ms_p99"] or 1e9) for t in hosted)  # type: ignore[operator]
        out["hosted_p99_ok"] = out["hosted_p99_ms_worst"] <= 10.0  # type: ignore[operator]
        out["summary"] = {f"{t['agents']} agents, {t['mode']}": {
            "p50_ms": t["latency_ms_p50"], "p99_ms": t["latency_ms_p99"], "remote_p99_ms": t["remote_latency_ms_p99"],
            "cpu_per_agent_pct": t["cpu_per_agent_pct"],
            "router_cpu_pct": t["router_cpu_pct"], "delivery": t["delivery"]}
            for t in teams + hosted if int(t["agents"]) in {h["agents"] for h in hosted}}  # type: ignore[call-overload]
    if not args.no_mission:
        mission = run_mission()
        print(json.dumps(mission), flush=True)
        out["fc12_mission"] = mission
        rtf = mission.get("real_time_factor")
        out["fc12_real_time"] = isinstance(rtf, float) and rtf >= 0.98
    cal = cal.again()
    print(cal.line(), file=sys.stderr)
    out.update(normalised(cal, Basis.PYTHON, shares=_cpu_shares(teams + hosted)))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
