"""One team across three hosts (network namespaces joined by veth pairs): host A runs the zenoh router, the SITL
fleet and the target; hosts B and C each run a router linked to A's and one agent host for half of FC-12's cameras,
MAVLink crossing the veth links as between companion computers and autopilots. The commands are docs/deploy.md's
"Three hosts" section, to the letter but for the addresses and file names.

FC-12 must reach the formation; then the link A-B is cut for 2 s and restored: no pass under the collision
distance, and the team recovers (every camera back within the mission's convergence tolerance).
"""

from __future__ import annotations

import os
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.mavlink.team_time import mission_time
from flycam_sitl.adapters.zenoh_bus import session
from flycam_sitl.apps.mission_run import metrics as mx
from flycam_sitl.apps.sitl.truth import TruthReader
from flycam_sitl.core.state import VehicleState
from tests.netns import Hosts, unavailable
from tests.proc_helpers import stop_all, wait_for

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc12_straight.toml"
WHY_NOT = unavailable()

pytestmark = [pytest.mark.slow, pytest.mark.fullstack,
              pytest.mark.skipif(WHY_NOT is not None, reason=f"multi-host test: {WHY_NOT}")]  # fmt: skip

CUT_AT_S = 30.0  # mission time of the cut (FC-12 is in formation well before)
CUT_FOR_S = 2.0
END_S = 75.0  # mission time at the end: 43 s after the link came back
READY_TIMEOUT_S = 300.0  # a process's 'ready' line (the SITL compiles and starts 12 vehicles) under load
START_TIMEOUT_S = 420.0  # take-off of 12 vehicles and every agent READY, on a loaded 2-core machine


def cli(*argv: str) -> list[str]:
    return [sys.executable, "-m", "flycam_sitl", *argv]


@pytest.mark.timeout(1800)
def test_fc12_across_three_hosts_reaches_the_formation_and_rides_out_a_cut_link(tmp_path: Path) -> None:
    mission = load_mission(MISSION)
    n = mission.formation.cameras
    shm = f"fcs_mh_{uuid.uuid4().hex[:10]}"
    utc_start = float(int(time.time()))  # the team clock (UTC of SYSTEM_TIME) at sim t = 0: truth <-> mission time
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(":")}
    procs = []
    names: list[str] = []
    with Hosts(names=("a", "b", "c"), links=(("a", "b"), ("a", "c"))) as hosts:
        a_b, a_c = hosts.address("a", "b"), hosts.address("a", "c")
        client = session.write_client_config(tmp_path / "client.json5", "tcp/127.0.0.1:7447")

        def start(host: str, name: str, argv: list[str], ready: str | None = None) -> None:
            procs.append(hosts.popen(host, argv, tmp_path / f"{name}.log", env=env, cwd=ROOT))
            names.append(name)
            if ready is not None:  # the next process needs this one: wait for its ready line, or its death
                log = tmp_path / f"{name}.log"
                ok = wait_for(lambda: ready in log.read_text(errors="replace") or procs[-1].poll() is not None,
                              READY_TIMEOUT_S, period=0.2)  # fmt: skip
                text = log.read_text(errors="replace")
                assert ok and ready in text, _logs(tmp_path, f"{name} not ready within {READY_TIMEOUT_S:g} s")

        try:
            # host A: the router (its own processes on loopback, B and C on their links), the SITL, the target
            start("a", "router_a", cli("router", "--listen", "tcp/127.0.0.1:7447", "--listen", f"tcp/{a_b}:7447",
                                       "--listen", f"tcp/{a_c}:7447"), ready="router ready")  # fmt: skip
            start("a", "sitl", cli("sitl", "--vehicles", str(n), "--bind", "0.0.0.0", "--airframe",
                                   "vehicles/lee2010.toml", "--truth-shm", shm, "--utc-start", str(utc_start)),
                  ready="fleet ready")  # fmt: skip
            start("a", "target", cli("target", "--mission", str(MISSION), "--zenoh", str(client),
                                     "--clock", "mavlink:udpin:127.0.0.1:14550"))  # fmt: skip
            # hosts B and C: a router linked to A's, an agent host for half the cameras, MAVLink to A's vehicles
            for host, ids, a_addr in (("b", "0-5", a_b), ("c", "6-11", a_c)):
                start(host, f"router_{host}", cli("router", "--listen", "tcp/127.0.0.1:7447",
                                                  "--connect", f"tcp/{a_addr}:7447"), ready="router ready")  # fmt: skip
                start(host, f"agents_{host}", cli("agent", "--id", ids, "--mavlink",
                                                  f"udpout:{a_addr}:{{14580+p(i)}}", "--mission", str(MISSION),
                                                  "--zenoh", str(client)))  # fmt: skip
            start("a", "observer", [sys.executable, str(ROOT / "tests" / "multihost_observer.py"),
                                    "tcp/127.0.0.1:7447", mission.name, str(START_TIMEOUT_S)])  # fmt: skip
            observer = procs[-1]
            try:
                observer.wait(START_TIMEOUT_S + 60)
            except Exception:  # noqa: BLE001 - reported below with every log
                pass
            said = (tmp_path / "observer.log").read_text(errors="replace")
            assert observer.returncode == 0 and "target_t0" in said, _logs(tmp_path, f"target never started: {said}")
            t0 = float(said.split("target_t0", 1)[1].split()[0])

            truth = TruthReader(shm, timeout=30.0)
            try:
                ts, xs = [], []
                cut_done = restored = False
                t_cut = t_back = None
                stall_deadline = time.monotonic() + 600.0  # a starved SITL still moves; a dead one does not
                while True:
                    t, rows, _spawn = truth.read()
                    tm = mission_time(t, t0, utc_start)  # the target's t0 is on the team clock (fly's rule)
                    if not ts or tm >= ts[-1] + mission.dk - 1e-9:
                        ts.append(tm)
                        xs.append(VehicleState(rows).x.copy())
                    if not cut_done and tm >= CUT_AT_S:
                        hosts.set_link("a", "b", up=False)
                        cut_done, t_cut = True, tm
                    if cut_done and not restored and tm >= (t_cut or 0.0) + CUT_FOR_S:
                        hosts.set_link("a", "b", up=True)
                        restored, t_back = True, tm
                    if tm >= END_S:
                        break
                    dead = [nm for nm, p in zip(names[:-1], procs[:-1], strict=True) if p.poll() is not None]
                    assert not dead, _logs(tmp_path, f"a process exited during the flight: {dead}")
                    assert time.monotonic() < stall_deadline, _logs(tmp_path, f"sim time stuck at {tm:.2f} s")
                    time.sleep(0.005)
            finally:
                truth.close()
        finally:
            stop_all(reversed(procs), timeout=15.0)

    t = np.array(ts)
    x = np.array(xs)
    keep = t >= 0.0
    t, x = t[keep], x[keep]
    R = np.broadcast_to(np.eye(3), (len(t), n, 3, 3))  # noqa: N806 - attitudes do not enter the goal error
    s = mx.series(mission, t, x, R)
    before = t <= CUT_AT_S
    err_cut = s.goal_error[before][-1]
    metrics = mx.summarize(mission, s, x)
    print(f"cut at {t_cut:.2f} s, back at {t_back:.2f} s; goal error at the cut max {err_cut.max():.4f} m, at the "
          f"end max {s.goal_error[-1].max():.4f} m; min separation {metrics['min_separation_m']:.2f} m; "
          f"time to converge {metrics['time_to_converge_s']}")  # fmt: skip
    # in formation before the cut: every camera within the mission's convergence tolerance over its last 5 s (the
    # 1 mm epsilon is printed above; how close a team flies under a loaded machine is the fly benchmarks' business)
    window = (t > CUT_AT_S - 5.0) & before
    assert s.goal_error[window].max() <= mission.converge_m, (
        f"not in formation before the cut: goal errors {np.round(s.goal_error[window].max(axis=0), 4).tolist()} m"
    )
    # no pass under the collision distance, the cut included
    assert metrics["collisions"] == [], f"collisions: {metrics['collisions']}"
    # recovered: every camera back within the convergence tolerance for the last 10 s
    tail = t > END_S - 10.0
    assert s.goal_error[tail].max() <= mission.converge_m, (
        f"not recovered: goal errors over the last 10 s {np.round(s.goal_error[tail].max(axis=0), 4).tolist()} m"
    )


def _logs(out: Path, what: str) -> str:
    tails = []
    for log in sorted(out.glob("*.log")):
        lines = log.read_text(errors="replace").splitlines()[-6:]
        tails.append(f"--- {log.name}\n" + "\n".join(lines))
    return what + "\n" + "\n".join(tails)
