"""``fly`` restarts its router and (``--restart-sitl``) its SITL fleet on the same ports (issue 24, section 4): the
clients reconnect, the rebooted vehicles take off again and the team flies back into its formation."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from proc_helpers import PATIENCE, pids_with

from flycam_sitl.adapters.zenoh_bus import session
from flycam_sitl.apps.mission_run import router_child, sitl_restart
from flycam_sitl.apps.mission_run.children import Crew
from flycam_sitl.apps.mission_run.outputs import FlyExit
from flycam_sitl.apps.mission_run.recovery import Recovery
from flycam_sitl.apps.mission_run.sitl_restart import FlySitl
from flycam_sitl.apps.sitl import FleetConfig, FleetProcess

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"


def test_the_router_config_listens_on_loopback_only_without_multicast(tmp_path: Path) -> None:
    p = session.write_router_config(tmp_path / "router.json5", "tcp/127.0.0.1:7999")
    cfg = json.loads(p.read_text().split("\n", 1)[1])
    assert cfg["mode"] == "router" and cfg["listen"]["endpoints"] == ["tcp/127.0.0.1:7999"]
    assert cfg["connect"]["endpoints"] == [] and cfg["scouting"]["multicast"]["enabled"] is False
    z = session.load_config_file(p)  # zenoh itself reads it
    assert json.loads(z.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7999"]


def test_a_fleet_resuming_a_team_clock_starts_it_where_the_team_is_now(tmp_path: Path) -> None:
    """--utc-resume UTC,WALL: sim t = 0 gets UTC + speed x the wall time since WALL, as the vehicles' SYSTEM_TIME
    says; the fleet prints that UTC when its loop starts."""
    from pymavlink import mavutil

    from flycam_sitl.apps.sitl.multi import CLOCK_LINE
    from flycam_sitl.testing.ports import fleet_ports

    utc, asked = 1.9e9, time.time() - 10.0
    cfg = FleetConfig(vehicles=1, speed=2.0, utc_resume=(utc, asked, 0.0), **fleet_ports(1).as_dict())
    with FleetProcess(cfg, ready_timeout=120.0 * PATIENCE) as fleet:
        end = time.monotonic() + 60.0 * PATIENCE
        while not any(ln.startswith(CLOCK_LINE) for ln in fleet.lines) and time.monotonic() < end:
            time.sleep(0.01)
        seen = time.time()  # the loop started before this
        (line,) = [ln for ln in fleet.lines if ln.startswith(CLOCK_LINE)]
        unix0 = float(line[len(CLOCK_LINE):])
        assert utc + 2.0 * 10.0 <= unix0 <= utc + 2.0 * (seen - asked) + 1e-3, (unix0 - utc, seen - asked)
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{cfg.gcs_port}", source_system=255)
        try:
            msg = gcs.recv_match(type="SYSTEM_TIME", blocking=True, timeout=30.0 * PATIENCE)
        finally:
            gcs.close()
        assert msg is not None
        assert msg.time_unix_usec * 1e-6 == pytest.approx(unix0 + msg.time_boot_ms * 1e-3, abs=0.01)
    assert FleetConfig(utc_resume=(utc, asked, 0.0), utc_start=utc).validate() == [
        "utc_resume: not with utc_start (one start of the clock)"]
    for bad in [(float("nan"), asked, 0.0), (utc, asked, -1.0), (utc, 5.0, 0.0)]:
        assert "utc_resume: must be two unix times" in FleetConfig(utc_resume=bad).validate()[0], bad
    assert FleetConfig(speed=2.0, utc_resume=(utc, asked, 1.5)).unix_start_at(asked + 4.0) == utc + 6.0


@pytest.mark.parametrize("bad", ["5,abc", "1.9e9", "1.9e9,1.9e9,-1", "1.9e9,nan", "1.9e9,1.9e9,1,2"])
def test_a_bad_utc_resume_is_refused_with_its_value(bad: str) -> None:
    from proc_helpers import cli_in_process

    out = cli_in_process("sitl", "--utc-resume", bad)
    assert out.returncode == 2 and "argument --utc-resume: expected UTC,WALL[,RATE]" in out.stderr, out.stderr
    assert repr(bad) in out.stderr
    both = cli_in_process("sitl", "--utc-resume", "1.9e9,1.9e9", "--utc-start", "1.9e9")
    assert both.returncode == 2 and "--utc-resume: not with utc_start" in both.stderr, both.stderr


def test_a_sitl_crash_loop_is_not_restarted_again(tmp_path: Path) -> None:
    with open(tmp_path / "sitl.log", "wb") as log:
        s = FlySitl(FleetProcess(FleetConfig(vehicles=2)), 1.8e9, 60.0, log, tmp_path / "sitl.log")
        now = time.monotonic()
        s.restarts = [now - 1.0] * (sitl_restart.RESTART_LIMIT - 1)
        assert s.may_restart(now)
        s.restarts.append(now)
        assert not s.may_restart(now)  # RESTART_LIMIT restarts within the window: a crash loop
        assert s.may_restart(now + sitl_restart.RESTART_WINDOW_S + 1.0)  # ... that long ago: a new crash


def test_without_restart_sitl_a_dead_fleet_ends_the_run(tmp_path: Path) -> None:
    said: list[str] = []
    with open(tmp_path / "sitl.log", "wb") as log:
        fleet = FleetProcess(FleetConfig(vehicles=2))
        fleet.proc = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
        fleet.proc.wait()
        s = FlySitl(fleet, 1.8e9, 60.0, log, tmp_path / "sitl.log")
        r = Recovery(Crew(), 2, tmp_path, 1.8e9, restart_agents=True, restart_sitl=False, say=said.append)
        with pytest.raises(RuntimeError, match="the SITL fleet exited with code 3"):
            r.on_sitl_death(s, None)
    assert r.losses == [] and said == []


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_fly_rides_out_a_router_restart_and_a_sitl_restart(tmp_path: Path) -> None:
    out = tmp_path / "restarts"
    stdout = out.with_suffix(".out")
    with open(stdout, "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", str(MISSION), "--out", str(out),
                                 "--speed", "2", "--duration", "90", "--restart-sitl"],
                                stdout=log, stderr=subprocess.STDOUT)  # fmt: skip

    def wait_line(text: str, timeout: float) -> None:
        end = time.monotonic() + PATIENCE * timeout
        while text not in stdout.read_text(errors="replace"):
            assert proc.poll() is None and time.monotonic() < end, f"no {text!r}: " + stdout.read_text()[-3000:]
            time.sleep(0.2)

    def kill(role: str) -> None:
        pids = [p for p in pids_with(str(out)) if role in Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")]
        assert len(pids) == 1, pids
        os.kill(pids[0], signal.SIGKILL)

    try:  # the SITL first, while the target is still close to the vehicles' spawn points
        wait_line("mission t=", 300)
        kill(b"sitl")
        wait_line("restarted the SITL fleet", 120)
        wait_line("every camera READY again after the SITL restart", 300)
        kill(b"router")
        wait_line("restarted the router on the same port", 60)
        wait_line("the bus is back: every camera READY again", 120)
        assert proc.wait(timeout=PATIENCE * 400) == FlyExit.DEGRADED, stdout.read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
    m = json.loads((out / "metrics.json").read_text())
    sitl, router = m["losses"]
    assert (router["process"], router["kind"], router["exit"]) == ("router", "router", "SIGKILL"), router
    assert router["restarted"] and router["rejoined_mission_t_s"] > router["mission_t_s"], router
    assert (sitl["process"], sitl["kind"], sitl["exit"]) == ("sitl", "sitl", "SIGKILL"), sitl
    assert sitl["agent_ids"] == [0, 1, 2, 3, 4, 5] and sitl["restarted_sim_t_s"] > sitl["sim_t_s"], sitl
    assert sitl["rejoined_mission_t_s"] > sitl["mission_t_s"], sitl
    # every vehicle rebooted disarmed on the ground, was armed again and flown back into OFFBOARD by its agent
    for after in sitl["vehicle_after"]:
        states = [(c["mode"], c["armed"]) for c in after["modes"]]  # from the loss on: the new boot's
        assert not states[0][1] and states[-1] == ("OFFBOARD", True), states
    for i in range(6):
        text = (out / "logs" / f"agent_{i}.log").read_text()
        assert text.count("vehicle rebooted or its SITL restarted") == 1, text[-2000:]
    # the team flew back into its formation, no pass under the collision distance, every camera flying
    assert m["collisions"] == [] and m["cameras_flying"] == [0, 1, 2, 3, 4, 5] and m["cameras_lost"] == []
    assert m["formation_reached"] and max(m["final_goal_error_m"]) < m["epsilon_m"], m["final_goal_error_m"]
    assert m["traffic"]["passes"] == []  # a rebooted fleet's vehicles have their agents: not traffic
    with np.load(out / "truth.npz") as z:
        t = z["t"]
    assert np.all(np.diff(t) > 0) and t[-1] >= 89.9  # the run's sim time goes on across the restart
    gap = sitl["restarted_sim_t_s"] - sitl["sim_t_s"]  # no samples while no vehicle was simulated: one gap, the
    big = np.diff(t)[np.diff(t) > 1.0]  # outage, in mission time less the target's moved start (its clock's jump)
    assert len(big) == 1 and big[0] == pytest.approx(gap, abs=3.0), (big, gap)
    assert (out / "logs" / "router.log").read_text().count(router_child.READY_LINE) == 2
    # the tlogs were added to, not started anew: both boots are in them (time_boot_ms goes back once)
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(out / "tlogs" / "vehicle_001.tlog"))
    boots = []
    while (msg := conn.recv_match(type="ATTITUDE")) is not None:
        boots.append(msg.time_boot_ms)
    conn.close()
    assert int(np.sum(np.diff(boots) < -1000)) == 1 and boots[0] < 60_000, boots[:3]
    assert pids_with(str(out)) == []
