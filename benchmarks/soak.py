"""Soak: ``fly --restart-agents`` under faults injected on a schedule; resources, exceptions, samples, recovery.

Runs ``flycam-sitl fly MISSION --restart-agents`` for ``--duration`` s of mission time (default 60 s of FC-6 at
speed 2, a few minutes; the hour of the issue: ``--mission mission/fc12_straight.toml --duration 3600 --speed K``)
and injects one fault every ``--fault-every`` s of mission time (none in the last ``--settle`` s), in turn:

- ``kill``: SIGKILL of a random agent process (fly restarts it; it re-finds its vehicle in Hold);
- ``mavlink-garbage``: 200 random datagrams to every agent's MAVLink port (its ``udpin``);
- ``zenoh-garbage``: 1 s of random / wrong-id / truncated payloads on every agent-state key and the target key.

Not injected here (tested in tests/test_fly_resilience.py instead): MAVLink link drops (need a relay between the
SITL and an agent) and router restarts (fly hosts the router in its own process).

Every ``--sample-every`` s it prints the RSS (MB) and open file descriptors summed over fly and its processes,
and at the end: the exceptions in every log (``Traceback``), the truth samples lost (expected duration / dk + 1 vs
recorded), the losses and rejoin times fly recorded, and the worst goal error over the cameras flying
``--settle`` s of mission time after each fault and at the end. Last line: one JSON object.

    python benchmarks/soak.py [--mission FILE] [--duration S] [--speed K] [--fault-every S] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from flycam_sitl.adapters.config.mission import Mission

ROOT = Path(__file__).resolve().parents[1]
FAULTS = ("kill", "mavlink-garbage", "zenoh-garbage")


def pids_of(out: Path) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if str(out) in (d / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def resources(pids: list[int]) -> tuple[float, int]:
    """(RSS MB, open fds) summed over ``pids``."""
    rss, fds = 0.0, 0
    for pid in pids:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
            m = re.search(r"VmRSS:\s+(\d+) kB", status)
            rss += int(m.group(1)) / 1024 if m else 0.0
            fds += len(os.listdir(f"/proc/{pid}/fd"))
        except OSError:
            continue
    return rss, fds


def mission_time(stdout: Path) -> float | None:
    found = re.findall(r"mission t=\s*([0-9.]+)/", stdout.read_text(errors="replace"))
    return float(found[-1]) if found else None


def agent_ports(out: Path) -> list[int]:
    ports = []
    for f in sorted((out / "agents").glob("*.toml")):
        cfg = tomllib.loads(f.read_text())
        for a in cfg.get("agent", []):
            url = a.get("mavlink", a.get("mavlink_url", ""))
            if url.startswith("udpin:"):
                ports.append(int(url.rsplit(":", 1)[1]))
    return ports


def kill_agent(out: Path, rng: random.Random) -> str:
    agents = [p for p in pids_of(out / "agents") if p != os.getpid()]
    if not agents:
        return "no agent to kill"
    pid = rng.choice(agents)
    os.kill(pid, signal.SIGKILL)
    return f"SIGKILL pid {pid}"


def mavlink_garbage(out: Path, rng: random.Random) -> str:
    ports = agent_ports(out)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for port in ports:
            for _ in range(200):
                s.sendto(rng.randbytes(rng.randint(1, 280)), ("127.0.0.1", port))
    return f"200 datagrams to each of {len(ports)} agent ports"


def zenoh_garbage(out: Path, fleet: str, mission: Mission, rng: random.Random) -> str:
    from flycam_sitl.adapters.zenoh_bus import codec, keys, session

    cameras, rho = mission.formation.cameras, mission.law.rho
    slots = mission.formation.offsets()  # garbage in the cells of the slots around the target's start

    text = (out / "zenoh.json5").read_text()
    router = re.search(r'"(tcp/127\.0\.0\.1:\d+)"', text)
    if router is None:
        return "no router endpoint"
    sent = 0
    with session.open_session(session.client_config(router.group(1))) as z:
        bad = [b"", b"\x00" * 7, rng.randbytes(codec.AGENT_SIZE), rng.randbytes(codec.TARGET_SIZE),
               codec.encode_agent(codec.AgentState(cameras + 3, 1.0, np.zeros(3), np.zeros(3)))]  # fmt: skip
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            for payload in bad:
                for key in [keys.agent_state(fleet, keys.cell_of(slots[i], rho), i) for i in range(cameras)] + [
                        keys.target_state(fleet)]:  # fmt: skip
                    z.put(key, payload)
                    sent += 1
            time.sleep(0.01)
    return f"{sent} bad payloads"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mission", default=str(ROOT / "mission" / "fc6_straight.toml"))
    ap.add_argument("--duration", type=float, default=60.0, help="mission seconds (3600: the hour)")
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--fault-every", type=float, default=12.0, metavar="S", help="mission seconds between faults")
    ap.add_argument("--sample-every", type=float, default=5.0, metavar="S")
    ap.add_argument("--settle", type=float, default=10.0, metavar="S", help="mission s after a fault to judge it")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.zenoh_bus import keys

    mission = load_mission(args.mission)
    fleet = keys.check_fleet(mission.name)
    out = Path(args.out or tempfile.mkdtemp(prefix="soak_"))
    stdout = out.with_suffix(".out")
    rng = random.Random(args.seed)
    with open(stdout, "wb") as fh:
        fly = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", args.mission, "--out", str(out),
                                "--duration", str(args.duration), "--speed", str(args.speed), "--restart-agents"],
                               stdout=fh, stderr=subprocess.STDOUT)  # fmt: skip
    print(f"soak: {mission.name}, {args.duration:g} s of mission at speed {args.speed:g}, a fault every "
          f"{args.fault_every:g} s of mission -> {out}", flush=True)  # fmt: skip
    while mission_time(stdout) is None:
        if fly.poll() is not None:
            print(stdout.read_text()[-3000:])
            return 1
        time.sleep(0.5)
    faults: list[dict[str, object]] = []
    usage: list[dict[str, float]] = []
    wall0 = time.monotonic()
    next_fault, next_sample, k = args.fault_every, wall0, 0
    while fly.poll() is None:
        now = time.monotonic()
        if now >= next_sample:
            next_sample += args.sample_every
            rss, fds = resources(sorted({fly.pid, *pids_of(out)} - {os.getpid()}))
            usage.append({"wall_s": round(now - wall0, 1), "rss_mb": round(rss, 1), "fds": fds})
            print(f"  wall {now - wall0:7.1f} s  mission t={mission_time(stdout)}  RSS {rss:7.1f} MB  fds {fds}",
                  flush=True)  # fmt: skip
        t = mission_time(stdout)
        if t is not None and t >= next_fault and t < args.duration - args.settle:
            next_fault += args.fault_every
            kind = FAULTS[k % len(FAULTS)]
            k += 1
            try:
                what = (kill_agent(out, rng) if kind == "kill" else mavlink_garbage(out, rng)
                        if kind == "mavlink-garbage" else zenoh_garbage(out, fleet, mission, rng))
            except (OSError, ValueError) as exc:  # the run may be ending
                what = f"not injected: {exc}"
            faults.append({"kind": kind, "mission_t_s": t, "what": what})
            print(f"  fault {kind} at mission t={t}: {what}", flush=True)
        time.sleep(0.2)
    return report(args, mission, out, fly.returncode, faults, usage)


def report(args: argparse.Namespace, mission: object, out: Path, code: int, faults: list[dict[str, object]],
           usage: list[dict[str, float]]) -> int:  # fmt: skip
    m = json.loads((out / "metrics.json").read_text())
    exceptions = {p.name: p.read_text(errors="replace").count("Traceback") for p in (out / "logs").glob("*.log")}
    dk = mission.dk  # type: ignore[attr-defined]
    expected = int(args.duration / dk) + 1
    with np.load(out / "truth.npz") as z:
        t, err = z["t"], z["goal_error"]
    flying = m.get("cameras_flying", list(range(err.shape[1])))
    for f in faults:
        tf = f["mission_t_s"]
        if isinstance(tf, float) and len(t):
            k = min(int(np.searchsorted(t, tf + args.settle)), len(t) - 1)
            f["goal_error_max_m_after_settle"] = round(float(err[k, flying].max()), 4)
    summary = {
        "mission": m["mission"], "exit": m.get("exit"), "fly_exit_code": code, "completed": m.get("completed"),
        "duration_s": m.get("duration_s"), "samples": m.get("samples"), "samples_expected": expected,
        "samples_lost": max(0, expected - int(m.get("samples", 0))), "exceptions": exceptions,
        "losses": [{k: x[k] for k in ("process", "mission_t_s", "exit", "rejoined_mission_t_s")} for x in m["losses"]],
        "faults": faults, "final_goal_error_flying_max_m": m.get("final_goal_error_flying_max_m"),
        "collisions": len(m.get("collisions", [])), "rss_mb": [u["rss_mb"] for u in usage],
        "fds": [u["fds"] for u in usage],
    }  # fmt: skip
    print(json.dumps(summary))
    return 0 if m.get("completed") else 1


if __name__ == "__main__":
    raise SystemExit(main())
