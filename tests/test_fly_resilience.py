"""``fly`` survives its parts (issue 11, section 1): a killed agent is recorded and the others fly on; with
``--restart-agents`` it comes back and re-reaches its slot; outputs are written atomically on every ending."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np
import pytest
from gcs_watch import OFFBOARD, ModeWatch
from proc_helpers import PATIENCE, pids_with, spawn_cli, stop_all, wait_for
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.modes import FlightMode, base_mode
from flycam_sitl.adapters.mavlink.tlog import TlogWriter
from flycam_sitl.apps.mission_run import losses as ls
from flycam_sitl.apps.mission_run import outputs
from flycam_sitl.apps.mission_run.outputs import FlyExit
from flycam_sitl.apps.mission_run.runner import Recording

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"


# ------------------------------------------------------------------------------------------------ units
def test_atomic_json_replaces_whole_files_and_leaves_no_temporary(tmp_path: Path) -> None:
    p = tmp_path / "metrics.json"
    outputs.write_json(p, {"a": 1})
    outputs.write_json(p, {"a": 2, "b": [1.5, None]})
    assert json.loads(p.read_text()) == {"a": 2, "b": [1.5, None]}
    assert [f.name for f in tmp_path.iterdir()] == ["metrics.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path: Path) -> None:
    p = tmp_path / "metrics.json"
    outputs.write_json(p, {"ok": True})
    with pytest.raises(TypeError):
        outputs.write_json(p, {"bad": object()})  # not JSON: fails before anything is written

    def half_then_die(fh: IO[bytes]) -> None:
        fh.write(b'{"ok": fal')
        raise KeyboardInterrupt("SIGTERM while writing")

    with pytest.raises(KeyboardInterrupt):
        outputs._write_atomic(p, half_then_die)
    assert json.loads(p.read_text()) == {"ok": True}
    assert sorted(f.name for f in tmp_path.iterdir()) == ["metrics.json"]


def test_atomic_npz_round_trips(tmp_path: Path) -> None:
    p = outputs.save_npz(tmp_path / "truth.npz", t=np.arange(4.0), x=np.ones((4, 2, 3)))
    with np.load(p) as z:
        assert z["t"].tolist() == [0.0, 1.0, 2.0, 3.0] and z["x"].shape == (4, 2, 3)


def test_exit_names() -> None:
    assert ls.exit_name(-9) == "SIGKILL" and ls.exit_name(-15) == "SIGTERM"
    assert ls.exit_name(3) == "LEFT_OFFBOARD" and ls.exit_name(0) == "OK" and ls.exit_name(77) == "exit 77"
    assert [e.value for e in FlyExit] == [0, 1, 2, 3, 130]


def test_formation_metrics_over_the_cameras_still_flying() -> None:
    m = {"time_to_formation_s": [1.0, None, 2.0], "final_goal_error_m": [0.001, 4.0, 0.0005]}
    got = ls.over_flying(m, 3, {1})
    assert got["cameras_flying"] == [0, 2] and got["cameras_lost"] == [1]
    assert got["formation_reached"] is True and got["formation_reached_all_cameras"] is False
    assert got["final_goal_error_flying_max_m"] == 0.001
    assert ls.over_flying(m, 3, set())["formation_reached"] is False
    assert ls.over_flying(m, 3, {0, 1, 2})["formation_reached"] is False  # nobody left flying


def test_recording_maps_wall_time_to_mission_time() -> None:
    rec = Recording(ts=[10.0, 10.04, 10.08], walls=[100.0, 100.02, 100.04], t0=10.02)
    assert rec.mission_t(100.03) == pytest.approx(0.04)
    assert rec.mission_t(99.0) is None  # before the target started
    assert Recording().mission_t(100.0) is None


def test_modes_after_a_loss_come_from_the_vehicle_tlog(tmp_path: Path) -> None:
    path = tmp_path / "vehicle_003.tlog"
    w = TlogWriter(path)
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    stamps = []
    for mode in (FlightMode.OFFBOARD, FlightMode.OFFBOARD, FlightMode.HOLD, FlightMode.HOLD, FlightMode.RTL):
        stamps.append(time.time())
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                               base_mode(mode, True), mode.custom_mode, mavlink.MAV_STATE_ACTIVE, 3)
        w.write_frames(hb.pack(mav))
        w.write_frames(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(gcs))  # a GCS: ignored
        time.sleep(0.01)
    w.close()
    changes = ls.modes_after(path, 3, stamps[1] - 0.001, lambda wall: round(wall - stamps[0], 2))
    assert [(c.mode, c.armed) for c in changes] == [("OFFBOARD", True), ("HOLD", True), ("RTL", True)]
    assert changes[1].mission_t_s is not None and changes[1].mission_t_s > changes[0].mission_t_s
    assert [c.mode for c in ls.modes_after(path, 3, 0.0, lambda wall: None, stamps[3])] == ["OFFBOARD", "HOLD"]
    assert ls.modes_after(path, 4, 0.0, lambda wall: None) == []  # another vehicle's
    assert ls.modes_after(tmp_path / "none.tlog", 3, 0.0, lambda wall: None) == []


# ------------------------------------------------------------------------------------------------ full stack
def fly_until_mission(out: Path, *args: str) -> tuple[subprocess.Popen[bytes], Path]:
    """Start ``fly`` (speed 2) and return once it prints mission progress (the target started)."""
    stdout = out.with_suffix(".out")
    log = open(stdout, "wb")  # noqa: SIM115 - the child owns it
    proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", str(MISSION), "--out", str(out),
                             "--speed", "2", *args], stdout=log, stderr=subprocess.STDOUT)  # fmt: skip
    end = time.monotonic() + PATIENCE * 300
    while "mission t=" not in stdout.read_text(errors="replace"):
        assert proc.poll() is None and time.monotonic() < end, stdout.read_text()[-3000:]
        time.sleep(0.2)
    return proc, stdout


def kill_agent(out: Path, name: str = "agent_2") -> None:
    pids = pids_with(str(out / "agents" / f"{name}.toml"))
    assert len(pids) == 1, pids
    os.kill(pids[0], signal.SIGKILL)


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(420)
def test_fly_flies_on_when_an_agent_is_killed(tmp_path: Path) -> None:
    out = tmp_path / "kill"
    proc, stdout = fly_until_mission(out, "--duration", "12")
    time.sleep(1.0)
    kill_agent(out)
    assert proc.wait(timeout=360) == FlyExit.DEGRADED, stdout.read_text()[-3000:]
    text = stdout.read_text()
    assert "agent2 exited with code -9 (SIGKILL)" in text and '"exit": "DEGRADED"' in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is True and m["reason"] is None and m["exit"] == "DEGRADED" and m["exit_code"] == 3
    (loss,) = m["losses"]
    assert loss["process"] == "agent2" and loss["agent_ids"] == [2] and loss["exit_code"] == -9
    assert loss["exit"] == "SIGKILL" and 0.0 < loss["mission_t_s"] < 12.0 and loss["restarted"] is False
    (after,) = loss["vehicle_after"]
    assert after["camera"] == 2 and len(after["position_at_loss_m"]) == 3 and len(after["position_end_m"]) == 3
    modes = after["modes"]  # the autopilot's offboard-loss failsafe took the vehicle (Hold, or RTL as real PX4)
    assert modes and modes[-1]["mode"] in ("HOLD", "RTL", "LAND"), modes
    assert all(c["mission_t_s"] >= loss["mission_t_s"] - 1.0 for c in modes), modes
    # the formation metrics are over the five cameras still flying; camera 2's own entries are kept
    assert m["cameras_flying"] == [0, 1, 3, 4, 5] and m["cameras_lost"] == [2]
    flying_err = [m["final_goal_error_m"][i] for i in m["cameras_flying"]]
    assert len(m["final_goal_error_m"]) == 6 and max(flying_err) < m["converge_m"], m["final_goal_error_m"]
    assert m["final_goal_error_flying_max_m"] == max(flying_err)
    # none between cameras still flying (the holding vehicle is invisible to them: docs/agent.md, a known gap)
    assert [c for c in m["collisions"] if 2 not in c["pair"]] == [] and m["duration_s"] >= 11.9
    with np.load(out / "truth.npz") as z:
        assert z["x"].shape[1:] == (6, 3) and z["t"][-1] >= 11.9 and z["goal_error"].shape == (len(z["t"]), 6)
    for name in ("distance_to_goal.png", "views.png"):
        assert (out / name).stat().st_size > 10_000
    assert pids_with(str(out)) == []


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(420)
def test_fly_restarts_a_killed_agent_which_re_reaches_its_slot(tmp_path: Path) -> None:
    out = tmp_path / "restart"
    # 32 s of mission: the new agent process starts in wall time (6 s of imports on a busy machine, x2 in sim time)
    # while the vehicle's offboard-loss failsafe flies RTL (climbing to 23 m); then it comes back down to its slot
    proc, stdout = fly_until_mission(out, "--duration", "32", "--restart-agents")
    time.sleep(1.0)
    kill_agent(out)
    assert proc.wait(timeout=360) == FlyExit.DEGRADED, stdout.read_text()[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert len(m["losses"]) == 1, m["losses"]
    (loss,) = m["losses"]
    assert loss["process"] == "agent2" and loss["exit"] == "SIGKILL" and loss["restarted"] is True
    assert loss["rejoined_mission_t_s"] is not None and loss["rejoined_mission_t_s"] > loss["mission_t_s"], loss
    assert m["cameras_flying"] == [0, 1, 2, 3, 4, 5] and m["cameras_lost"] == []
    # the restarted agent took its vehicle back into OFFBOARD (from the failsafe's Hold, or still in OFFBOARD when the
    # new process streamed setpoints within the 1 s offboard-loss timeout) and flew it to its slot
    modes = [c["mode"] for c in loss["vehicle_after"][0]["modes"]]
    assert modes[-1] == "OFFBOARD" and set(modes) <= {"OFFBOARD", "HOLD", "RTL"}, modes
    assert m["final_goal_error_m"][2] < m["converge_m"], m["final_goal_error_m"]
    assert max(m["final_goal_error_m"]) < m["converge_m"]
    assert [c for c in m["collisions"] if 2 not in c["pair"]] == []
    log = (out / "logs" / "agent_2.log").read_text()
    assert log.count("waiting for a vehicle") == 2 and "re-found its vehicle airborne in" in log


# ------------------------------------------------------------------------------------------------ link drop
class Relay:
    """A real UDP relay between a vehicle's API link and its agent that can drop every datagram for a while: the
    vehicle sends to ``vehicle_dest``, the relay forwards to the agent's ``udpin`` port and the replies back."""

    def __init__(self, vehicle_dest: int, agent_port: int) -> None:
        import socket
        import threading

        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind(("127.0.0.1", vehicle_dest))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        self.agent = ("127.0.0.1", agent_port)
        self.vehicle: tuple[str, int] | None = None
        self.dropping = False
        self.dropped = 0
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        import select

        while not self._stop:
            ready, _, _ = select.select([self.a, self.b], [], [], 0.05)
            for s in ready:
                data, addr = s.recvfrom(65536)
                if self.dropping:
                    self.dropped += 1
                elif s is self.a:
                    self.vehicle = addr
                    self.b.sendto(data, self.agent)
                elif self.vehicle is not None:
                    self.a.sendto(data, self.vehicle)

    def close(self) -> None:
        self._stop = True
        self._t.join(2)
        self.a.close()
        self.b.close()


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(400)
def test_agent_rides_out_a_link_drop_a_target_restart_and_a_router_restart(tmp_path: Path) -> None:
    """One vehicle, its agent, the target; this process is the zenoh router. In turn: the MAVLink link drops for
    10 s, the target is killed and restarted, the router is restarted. After each the agent flies its slot again, and
    it logs each transition once."""
    import contextlib

    import zenoh

    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.ports import free_udp_block
    from flycam_sitl.adapters.zenoh_bus import session
    from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
    from flycam_sitl.core.formation import goal_kinematics
    from flycam_sitl.core.target import target_state

    base, api, gcsl, gcs, agent_port = (free_udp_block(1) for _ in range(5))
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "z.json5", router)
    mission = load_mission(MISSION)
    fleet = "ridesout"
    procs: dict[str, subprocess.Popen[bytes]] = {}
    relay = Relay(base, agent_port)
    modes: ModeWatch | None = None
    log = tmp_path / "agent0.log"

    def text() -> str:
        return log.read_text(errors="replace")

    target_argv = ["target", "--mission", str(MISSION), "--zenoh", str(zfile), "--fleet", fleet,
                   "--clock", f"mavlink:udpout:127.0.0.1:{gcsl}", "--wait-agents", "1"]  # fmt: skip

    @contextlib.contextmanager
    def bus() -> Iterator[tuple[NeighbourTable, TargetWatch]]:
        with zenoh.open(session.router_config(router)) as z:
            table, target = NeighbourTable(own_id=-1, stale_after_s=0.5), TargetWatch()
            with table.attached(z, fleet), target.attached(z, fleet):
                yield table, target

    def in_slot(table: NeighbourTable, target: TargetWatch, tol: float = 0.5) -> bool:
        states, tgt = table.present(), target.latest()
        if len(states) != 1 or tgt is None or not tgt.started:
            return False
        s = states[0]
        g = goal_kinematics(target_state(mission.target, [s.t - tgt.t0]), mission.formation.offsets())
        return float(np.linalg.norm(s.x - g.g[0, 0])) < tol

    try:
        procs["sitl"] = spawn_cli(["sitl", "--vehicles", "1", "--base-port", str(base), "--gcs-port", str(gcs),
                                   "--api-local-base", str(api), "--gcs-local-base", str(gcsl), "--speed", "2",
                                   "--airframe", str(mission.airframe_path)], tmp_path / "sitl.log")  # fmt: skip
        modes = ModeWatch([gcsl])
        procs["target"] = spawn_cli(target_argv, tmp_path / "target.log")
        procs["agent"] = spawn_cli(["agent", "--id", "0", "--mavlink", f"udpin:127.0.0.1:{agent_port}", "--mission",
                                    str(MISSION), "--zenoh", str(zfile), "--fleet", fleet], log)  # fmt: skip
        with bus() as (table, target):
            assert wait_for(lambda: "READY -> FORMATION" in text(), 180), text()[-2000:]
            assert wait_for(lambda: in_slot(table, target), 60), text()[-2000:]
            # 1. the MAVLink link drops for 10 s: the autopilot's failsafe takes the vehicle; once the link is back
            #    the agent takes it back into OFFBOARD and into its slot
            relay.dropping = True
            assert wait_for(lambda: modes.modes.get(1) not in (None, OFFBOARD), 8.0), modes.modes
            time.sleep(10.0)
            relay.dropping = False
            assert relay.dropped > 100
            assert wait_for(lambda: "taking it back into OFFBOARD" in text(), 15.0), text()[-2000:]
            assert wait_for(lambda: modes.modes.get(1) == OFFBOARD, 15.0), modes.modes
            assert wait_for(lambda: text().count("READY -> FORMATION") == 2, 15.0), text()[-2000:]
            assert wait_for(lambda: in_slot(table, target), 60.0), text()[-2000:]
            # 2. the target dies: the agent holds (still in OFFBOARD); a new target starts at once (the agent is
            #    READY) and the agent flies the slot of the new trajectory
            procs["target"].send_signal(signal.SIGKILL)
            procs["target"].wait(10)
            assert wait_for(lambda: "target lost" in text(), 5.0), text()[-2000:]
            time.sleep(1.0)
            assert modes.modes.get(1) == OFFBOARD and procs["agent"].poll() is None
            procs["target"] = spawn_cli(target_argv, tmp_path / "target2.log")
            assert wait_for(lambda: "target back" in text(), 60.0), text()[-2000:]
            assert wait_for(lambda: in_slot(table, target), 60.0), text()[-2000:]
        # 3. the router restarts (this process closes it and opens a new one on the same port 2 s later)
        time.sleep(2.0)
        with bus() as (table, target):
            assert wait_for(lambda: len(table.present()) == 1 and target.latest() is not None, 30.0), text()[-2000:]
            assert wait_for(lambda: in_slot(table, target), 60.0), text()[-2000:]
            assert modes.modes.get(1) == OFFBOARD and procs["agent"].poll() is None
            out = text()  # (before this router closes too)
        # each transition logged once per occurrence: the 10 s drop is one loss; a loaded machine may add short ones
        # (LINK_LOST_S is 1 s of wall time without telemetry: a SITL loop starved that long is silent too), so the
        # counts are not fixed, only paired and never a give-up
        lost, back = out.count("vehicle link lost"), out.count("vehicle link back after")
        assert lost >= 1 and back == lost, out
        assert out.count("taking it back into OFFBOARD") >= 1 and "LEFT_OFFBOARD" not in out
        assert out.count("target lost") == out.count("target back") and out.count("target lost") in (1, 2), out
    finally:
        relay.close()
        if modes is not None:
            modes.close()
        stop_all(procs.values())


def test_crew_reports_each_death_once_and_restarts_into_the_same_log(tmp_path: Path) -> None:
    from flycam_sitl.apps.mission_run.children import Child, Crew

    crew = Crew()
    log = tmp_path / "agents_0-1.log"
    child = crew.add(Child("agents0-1", ["agent", "--no-such-option"], log, (0, 1)))  # exits 2 (usage)
    assert wait_for(lambda: not child.alive, 60.0)
    (dead,) = crew.deaths()
    assert dead is child and dead.proc.returncode == 2 and crew.deaths() == []
    first = log.read_text()
    assert "--no-such-option" in first
    new = crew.restart(dead)
    assert crew.children == [new] and new.agent_ids == (0, 1) and new.restarts == 1 and new.name == "agents0-1"
    assert wait_for(lambda: not new.alive, 60.0)
    assert [c.name for c in crew.deaths()] == ["agents0-1"]
    assert crew.stop() == {"agents0-1": 2}
    assert log.read_text().startswith(first) and log.read_text().count("--no-such-option") == 2  # appended


def test_a_moved_target_start_maps_the_samples_since_the_sitl_restart() -> None:
    rec = Recording(ts=[10.0, 10.1, 10.2, 20.0, 20.1], t0s=[np.nan, 10.05, 10.05, 10.05, 10.05], t0=10.05)
    rec.since_restart = 3  # the fleet restarted before the sample at 20.0
    rec.move_t0(12.0)
    assert rec.t0 == 12.0 and np.isnan(rec.t0s[0]) and rec.t0s[1:] == [10.05, 10.05, 12.0, 12.0]
    rec.t0s.append(12.0)
    rec.move_t0(12.5)  # a later move: from now on only
    assert rec.t0s[1:] == [10.05, 10.05, 12.0, 12.0, 12.0] and rec.t0 == 12.5
