"""Soak: ``fly --restart-agents --restart-sitl`` under faults on a schedule; resources, exceptions, samples, recovery.

Runs ``flycam-sitl fly MISSION --restart-agents --restart-sitl`` for ``--minutes`` of wall time (default 30; fly's
``--duration`` is set so that it cannot end first, and the soak stops it with SIGINT, as a user would: its outputs
must still be written), or for ``--duration`` s of mission time if given, and injects one fault every
``--fault-every`` s of mission time (none in the last ``--settle`` s), in turn:

- ``kill``: SIGKILL of an agent process, the one killed least so far, never one fly would not restart again (fly
  restarts each at most 3 times; then the turn is skipped); it re-finds its vehicle in Hold or RTL; meanwhile fly's
  traffic bridge publishes the vehicle for the others' repulsion;
- ``mavlink-garbage``: 200 random datagrams to every agent's MAVLink port (its ``udpin``);
- ``zenoh-garbage``: 1 s of random / wrong-id / truncated payloads on every agent-state and traffic key and the
  target key;
- ``link-loss``: a random vehicle's MAVLink signal lost for ``--link-loss-s`` (MAV_CMD_INJECT_FAILURE
  SYSTEM_MAVLINK_SIGNAL OFF then OK on its GCS socket, after SYS_FAILURE_EN = 1: the vehicle sends nothing on any
  link; PX4 vehicles only, as the parameter is PX4's);
- ``router-restart``: SIGKILL of fly's zenoh router (fly starts it again on the same port; every client reconnects);
- ``sitl-restart``: SIGKILL of the SITL fleet in flight (fly starts it again on the same ports: every vehicle
  reboots on the ground at its spawn point, the agents take off again and fly back to the target, wherever it has
  got to), at most ``--sitl-restarts`` times (default 3; later turns skip it). The next fault waits until every
  camera is READY again (fly says so), at most ``--settle`` x 10 s of mission time.

Every ``--sample-every`` s it samples the RSS (MB) of every process (fly, sitl, target, each agent; a restarted
agent is a new process) and the open file descriptors, and at the end reports: per process the RSS first / last /
max and its slope (MB per minute, least squares over the samples after the first minute; "flat" below
``--flat-mb-per-min``), the exceptions in every log (``Traceback``), the truth samples lost, the outputs missing or
unreadable, the processes of the run still alive 10 s after fly exited (orphans), the losses and rejoin times fly
recorded, the traffic it published, and the worst goal error over the cameras flying ``--settle`` s of mission time
after each fault. Last line: one JSON object.

    python benchmarks/soak.py [--minutes M] [--mission FILE] [--duration S] [--speed K] [--fault-every S] [--out DIR]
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
FAULTS = ("kill", "mavlink-garbage", "zenoh-garbage", "link-loss", "router-restart", "sitl-restart")
RECOVERED_M = 0.1  # largest goal error of a team back in formation after a fault (m)
SITL_BACK = "every camera READY again after the SITL restart"  # what fly prints once its cameras are back
OUTPUTS = ("metrics.json", "truth.npz", "distance_to_goal.png", "views.png", "trajectories.png", "flight.gif")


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


def role_of(pid: int, fly_pid: int) -> str:
    """fly, sitl, target, view or the agent file's name (agent_2, agents_0-5) of a process of the run."""
    if pid == fly_pid:
        return "fly"
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return "gone"
    for a in argv:
        if a.endswith(".toml") and "/agents/" in a:
            return Path(a).stem
    for name in ("sitl", "target", "view", "router"):
        if name in argv:
            return name
    return "other"


def rss_mb(pid: int) -> float | None:
    try:
        m = re.search(r"VmRSS:\s+(\d+) kB", Path(f"/proc/{pid}/status").read_text())
    except OSError:
        return None
    return int(m.group(1)) / 1024 if m else None


def rss_figures(series: dict[tuple[str, int], list[tuple[float, float]]], skip_s: float) -> dict[str, object]:
    """Per process (role and pid): samples, RSS first / last / max (MB) and the least-squares slope (MB/min) over
    the samples after ``skip_s`` of its life (start-up growth is not a leak)."""
    out: dict[str, object] = {}
    for (role, pid), pts in sorted(series.items()):
        w = np.array([p[0] for p in pts])
        r = np.array([p[1] for p in pts])
        late = w >= w[0] + skip_s
        slope = None
        if late.sum() >= 3 and np.ptp(w[late]) > 0:
            slope = round(float(np.polyfit(w[late] / 60.0, r[late], 1)[0]), 3)
        out[f"{role}[{pid}]"] = {"samples": len(pts), "life_s": round(float(w[-1] - w[0]), 1),
                                 "first_mb": round(float(r[0]), 1), "last_mb": round(float(r[-1]), 1),
                                 "max_mb": round(float(r.max()), 1), "slope_mb_per_min": slope}  # fmt: skip
    return out


def gcs_sockets(out: Path) -> dict[int, tuple[int, int]]:
    """vehicle index -> (sysid, GCS socket port), by the addressing rule from the SITL's command line (fly passes
    it its bases: --vehicles, --sysid-base, --gcs-local-base)."""
    from flycam_sitl.adapters.mavlink.addressing import port_offset, sysid_of

    for pid in pids_of(out):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        if "sitl" in argv and "--gcs-local-base" in argv:
            opt = {argv[k]: argv[k + 1] for k in range(len(argv) - 1) if argv[k].startswith("--")}
            n, base = int(opt.get("--vehicles", "1")), int(opt["--gcs-local-base"])
            sysid_base = int(opt.get("--sysid-base", "1"))
            return {i: (sysid_of(i, sysid_base), base + port_offset(i)) for i in range(n)}
    return {}


def link_loss(out: Path, rng: random.Random, seconds: float) -> str:
    """A random vehicle's MAVLink signal off for ``seconds`` (wall), then on again."""
    from pymavlink.dialects.v20 import common as mavlink

    socks = gcs_sockets(out)
    if not socks:
        return "no vehicle GCS socket in logs/sitl.log"
    i = rng.choice(sorted(socks))
    sysid, port = socks[i]
    mav = mavlink.MAVLink(None, srcSystem=254, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))

        def send(msg: mavlink.MAVLink_message) -> None:
            s.sendto(msg.pack(mav), ("127.0.0.1", port))

        send(mavlink.MAVLink_param_set_message(sysid, 1, b"SYS_FAILURE_EN", 1.0, mavlink.MAV_PARAM_TYPE_INT32))
        time.sleep(0.2)
        unit = mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL
        send(mavlink.MAVLink_command_long_message(sysid, 1, mavlink.MAV_CMD_INJECT_FAILURE, 0, unit,
                                                  mavlink.FAILURE_TYPE_OFF, 0, 0, 0, 0, 0))  # fmt: skip
        time.sleep(seconds)
        for _ in range(3):  # the answer is muted too: say it three times
            send(mavlink.MAVLink_command_long_message(sysid, 1, mavlink.MAV_CMD_INJECT_FAILURE, 0, unit,
                                                      mavlink.FAILURE_TYPE_OK, 0, 0, 0, 0, 0))  # fmt: skip
            time.sleep(0.05)
    return f"vehicle {i} (sysid {sysid}) silent for {seconds:g} s"


def missing_outputs(out: Path) -> list[str]:
    bad = []
    for name in OUTPUTS:
        p = out / name
        if not p.exists() or p.stat().st_size == 0:
            bad.append(f"{name}: missing")
            continue
        try:
            if name.endswith(".json"):
                json.loads(p.read_text())
            elif name.endswith(".npz"):
                with np.load(p) as z:
                    _ = z["t"]
        except (ValueError, OSError, KeyError) as exc:
            bad.append(f"{name}: unreadable ({exc})")
    return bad


def _ancestors() -> set[int]:
    """This process and its parents (a ``timeout`` or shell that started the soak names ``out`` too)."""
    out, pid = set(), os.getpid()
    while pid > 1:
        out.add(pid)
        try:
            pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            break
    return out


def orphans(out: Path, wait_s: float = 10.0) -> list[str]:
    """The processes of the run (their command line names ``out``) still alive ``wait_s`` after fly exited."""
    end = time.monotonic() + wait_s
    mine = _ancestors()
    left = [p for p in pids_of(out) if p not in mine]
    while left and time.monotonic() < end:
        time.sleep(0.5)
        left = [p for p in pids_of(out) if p not in mine]
    return [f"{p}: {role_of(p, -1)}" for p in left]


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


def kill_agent(out: Path, rng: random.Random, kills: dict[str, int]) -> str:
    """SIGKILL of the agent process killed least so far (``kills``: per agent file), a random one among those; none
    that fly has restarted MAX_RESTARTS times already (it would not come back)."""
    from flycam_sitl.apps.mission_run.recovery import MAX_RESTARTS

    agents = {p: r for p in pids_of(out / "agents") if p != os.getpid()
              and kills.get(r := role_of(p, -1), 0) < MAX_RESTARTS}  # fmt: skip
    if not agents:
        return "skipped: no agent fly would restart again"
    fewest = min(kills.get(r, 0) for r in agents.values())
    pid = rng.choice(sorted(p for p, r in agents.items() if kills.get(r, 0) == fewest))
    kills[agents[pid]] = fewest + 1
    os.kill(pid, signal.SIGKILL)
    return f"SIGKILL pid {pid} ({agents[pid]})"


def kill_role(out: Path, role: str) -> str:
    """SIGKILL of the run's process of ``role`` (router, sitl)."""
    mine = _ancestors()
    pids = [p for p in pids_of(out) if role_of(p, -1) == role and p not in mine]
    if not pids:
        return f"no {role} process"
    for pid in pids:
        os.kill(pid, signal.SIGKILL)
    return f"SIGKILL pid {', '.join(map(str, pids))} ({role})"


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
                cells = [keys.cell_of(slots[i], rho) for i in range(cameras)]
                for key in [keys.agent_state(fleet, c, i) for i, c in enumerate(cells)] + [
                        keys.traffic_state(fleet, c, i) for i, c in enumerate(cells)] + [
                        keys.target_state(fleet)]:  # fmt: skip
                    z.put(key, payload)
                    sent += 1
            time.sleep(0.01)
    return f"{sent} bad payloads"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mission", default=str(ROOT / "mission" / "fc6_straight.toml"))
    ap.add_argument("--minutes", type=float, default=30.0, help="wall minutes of soak (default 30)")
    ap.add_argument("--duration", type=float, default=None,
                    help="mission seconds instead (fly ends by itself; default: run --minutes of wall time)")
    ap.add_argument("--link-loss-s", type=float, default=3.0, help="wall s of a link-loss fault")
    ap.add_argument("--flat-mb-per-min", type=float, default=0.5, help="RSS slope below which a process is flat")
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--fault-every", type=float, default=60.0, metavar="S", help="mission seconds between faults")
    ap.add_argument("--sample-every", type=float, default=5.0, metavar="S")
    ap.add_argument("--settle", type=float, default=10.0, metavar="S", help="mission s after a fault to judge it")
    ap.add_argument("--sitl-restarts", type=int, default=3, help="SITL restarts at most (default 3)")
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
    from calibration import Calibration

    args.calibration = Calibration.measure()  # the same-run calibration (benchmarks/calibration.py)
    print(f"soak: calibration {args.calibration.line()}, load {os.getloadavg()}", flush=True)
    by_wall = args.duration is None
    # fly must not end first (its --duration is at most 3600 s: at speed K that is 3600 / K s of wall time at best)
    duration = min(3600.0, args.minutes * 60.0 * args.speed * 4) if by_wall else args.duration
    args.mission_duration = duration
    with open(stdout, "wb") as fh:
        fly = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", args.mission, "--out", str(out),
                                "--duration", str(duration), "--speed", str(args.speed), "--restart-agents",
                                "--restart-sitl", "--startup-timeout", "900"],
                               stdout=fh, stderr=subprocess.STDOUT)  # fmt: skip
    what = f"{args.minutes:g} min of wall time" if by_wall else f"{duration:g} s of mission"
    print(f"soak: {mission.name}, {what} at speed {args.speed:g}, a fault every {args.fault_every:g} s of mission "
          f"-> {out}", flush=True)  # fmt: skip
    while mission_time(stdout) is None:
        if fly.poll() is not None:
            print(stdout.read_text()[-3000:])
            return 1
        time.sleep(0.5)
    mine = _ancestors()
    faults: list[dict[str, object]] = []
    usage: list[dict[str, float]] = []
    per_process: dict[tuple[str, int], list[tuple[float, float]]] = {}
    wall0 = time.monotonic()
    stop_at = wall0 + args.minutes * 60.0 if by_wall else float("inf")
    interrupted = False
    next_fault, next_sample, k = args.fault_every, wall0, 0
    kills: dict[str, int] = {}
    sitl_wait: float | None = None  # mission time until which the next fault waits for a SITL restart's recovery
    while fly.poll() is None:
        now = time.monotonic()
        if now >= stop_at and not interrupted:
            fly.send_signal(signal.SIGINT)  # the end of the soak: fly writes its outputs and stops its processes
            interrupted = True
        if now >= next_sample and not interrupted:  # the soak's figures: the run, not fly's closing plots
            next_sample += args.sample_every
            pids = sorted({fly.pid, *pids_of(out)} - mine)
            rss, fds = resources(pids)
            for pid in pids:
                mb = rss_mb(pid)
                if mb is not None:
                    per_process.setdefault((role_of(pid, fly.pid), pid), []).append((now - wall0, mb))
            usage.append({"wall_s": round(now - wall0, 1), "rss_mb": round(rss, 1), "fds": fds})
            print(f"  wall {now - wall0:7.1f} s  mission t={mission_time(stdout)}  RSS {rss:7.1f} MB  fds {fds}",
                  flush=True)  # fmt: skip
        t = mission_time(stdout)
        if sitl_wait is not None and t is not None:
            backs = stdout.read_text(errors="replace").count(SITL_BACK)
            if backs >= sum(1 for f in faults if f["kind"] == "sitl-restart") or t >= sitl_wait:
                sitl_wait, next_fault = None, max(next_fault, t + args.fault_every)
        if (t is not None and t >= next_fault and t < duration - args.settle and not interrupted
                and now < stop_at - 60.0 and sitl_wait is None):  # fmt: skip
            next_fault += args.fault_every
            kind = FAULTS[k % len(FAULTS)]
            k += 1
            if kind == "sitl-restart" and sum(f["kind"] == kind for f in faults) >= args.sitl_restarts:
                kind = FAULTS[k % len(FAULTS)]
                k += 1
            try:
                what = (kill_agent(out, rng, kills) if kind == "kill" else mavlink_garbage(out, rng)
                        if kind == "mavlink-garbage" else link_loss(out, rng, args.link_loss_s)
                        if kind == "link-loss" else kill_role(out, "router") if kind == "router-restart"
                        else kill_role(out, "sitl") if kind == "sitl-restart"
                        else zenoh_garbage(out, fleet, mission, rng))  # fmt: skip
            except (OSError, ValueError) as exc:  # the run may be ending
                what = f"not injected: {exc}"
            if kind == "sitl-restart":
                sitl_wait = t + 10.0 * args.settle
            faults.append({"kind": kind, "mission_t_s": t, "what": what})
            print(f"  fault {kind} at mission t={t}: {what}", flush=True)
        time.sleep(0.2)
    left = orphans(out)
    return report(args, mission, out, fly.returncode, faults, usage, per_process, left, interrupted,
                  time.monotonic() - wall0)  # fmt: skip


def report(args: argparse.Namespace, mission: object, out: Path, code: int, faults: list[dict[str, object]],
           usage: list[dict[str, float]], per_process: dict[tuple[str, int], list[tuple[float, float]]],
           left: list[str], interrupted: bool, wall_s: float) -> int:  # fmt: skip
    lost_outputs = missing_outputs(out)
    if (out / "metrics.json").exists() and "metrics.json: missing" not in lost_outputs:
        m = json.loads((out / "metrics.json").read_text())
    else:
        m = {"mission": getattr(mission, "name", "?"), "losses": []}
    rss = rss_figures(per_process, skip_s=60.0)
    slopes = {k: v["slope_mb_per_min"] for k, v in rss.items()  # type: ignore[index]
              if v["slope_mb_per_min"] is not None and v["life_s"] >= 300}  # type: ignore[index]  # fmt: skip
    not_flat = {k: s for k, s in slopes.items() if abs(s) >= args.flat_mb_per_min}
    exceptions = {p.name: p.read_text(errors="replace").count("Traceback") for p in (out / "logs").glob("*.log")}
    dk = mission.dk  # type: ignore[attr-defined]
    flown = float(m.get("duration_s") or 0.0)
    expected = int((flown if interrupted else args.mission_duration) / dk) + 1
    t, err = np.zeros(0), np.zeros((0, 1))
    if (out / "truth.npz").exists():
        with np.load(out / "truth.npz") as z:
            if "goal_error" in z:
                t, err = z["t"], z["goal_error"]
    flying = m.get("cameras_flying", list(range(err.shape[1])))
    for f in faults:
        tf = f["mission_t_s"]
        if isinstance(tf, float) and len(t) and flying:
            k = min(int(np.searchsorted(t, tf + args.settle)), len(t) - 1)
            f["goal_error_max_m_after_settle"] = round(float(err[k, flying].max()), 4)
            after = np.flatnonzero((t > tf) & (err[:, flying].max(axis=1) < RECOVERED_M))
            f["back_within_0.1m_after_s"] = round(float(t[after[0]] - tf), 2) if len(after) else None
    # a SITL restart's outage: no vehicle simulated, so no truth sample (not a lost one)
    outage_s = sum(x["restarted_sim_t_s"] - x["sim_t_s"] for x in m["losses"]
                   if x.get("kind") == "sitl" and x.get("restarted_sim_t_s") is not None)  # fmt: skip
    expected -= int(outage_s / dk)
    summary = {
        "mission": m["mission"], "exit": m.get("exit"), "fly_exit_code": code, "completed": m.get("completed"),
        "duration_s": m.get("duration_s"), "samples": m.get("samples"), "samples_expected": expected,
        "samples_lost": max(0, expected - int(m.get("samples", 0))), "exceptions": exceptions,
        "losses": [{k: x.get(k) for k in ("process", "kind", "mission_t_s", "exit", "rejoined_mission_t_s")}
                   for x in m["losses"]], "sitl_outage_s": round(outage_s, 2),
        "faults": faults, "final_goal_error_flying_max_m": m.get("final_goal_error_flying_max_m"),
        "collisions": len(m.get("collisions", [])), "traffic": m.get("traffic"),
        "wall_s": round(wall_s, 1), "ended_by": "soak's SIGINT" if interrupted else "fly's --duration",
        "lost_outputs": lost_outputs, "orphans": left, "rss_per_process": rss, "rss_not_flat": not_flat,
        "rss_total_mb": [u["rss_mb"] for u in usage], "fds": [u["fds"] for u in usage],
        "calibration": args.calibration.again().as_dict(),
        "load_avg_at_end": list(os.getloadavg()),
    }  # fmt: skip
    print(json.dumps(summary))
    ok = not lost_outputs and not left and (m.get("completed") or interrupted)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
