"""Agents fly vehicles of a separately started ``flycam-sitl sitl`` given only their MAVLink URLs; garbage on the
zenoh keys changes nothing; a killed or frozen agent leaves its neighbours and its vehicle holds."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from gcs_watch import OFFBOARD, RTL, ModeWatch
from proc_helpers import spawn_cli, stop_all, wait_for

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.adapters.zenoh_bus import codec, keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.core.formation import goal_kinematics
from flycam_sitl.core.target import target_state

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"
FLEET = "agenttest"
N = 3
SPEED = 2.0


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(150)
def test_agents_fly_a_separate_sitl_and_survive_failures(tmp_path: Path) -> None:
    base, api, gcsl, gcs = (free_udp_block(N), free_udp_block(N), free_udp_block(N), free_udp_block(1))
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "z.json5", router)
    mission = load_mission(MISSION)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    watch_modes: ModeWatch | None = None
    try:
        procs["sitl"] = spawn_cli(["sitl", "--vehicles", str(N), "--base-port", str(base), "--gcs-port", str(gcs),
                                "--api-local-base", str(api), "--gcs-local-base", str(gcsl), "--speed", str(SPEED),
                                "--airframe", str(mission.airframe_path)], tmp_path / "sitl.log")
        watch_modes = ModeWatch([gcsl + i for i in range(N)])
        procs["target"] = spawn_cli(["target", "--mission", str(MISSION), "--zenoh", str(zfile), "--fleet", FLEET,
                                  "--clock", f"mavlink:udpout:127.0.0.1:{gcsl}", "--wait-agents", str(N)],
                                 tmp_path / "target.log")
        # the target follows vehicle 1's clock by talking to its GCS link (a second remote of that link)
        for i in range(N):  # only the MAVLink URL (plus the mission and the bus) per agent; agent 2 speaks first
            url = f"udpout:127.0.0.1:{api + i}" if i == 2 else f"udpin:127.0.0.1:{base + i}"  # (as in docker/)
            procs[f"agent{i}"] = spawn_cli(["agent", "--id", str(i), "--mavlink", url,
                                         "--mission", str(MISSION), "--zenoh", str(zfile), "--fleet", FLEET],
                                        tmp_path / f"agent{i}.log")
        with zenoh.open(session.router_config(router)) as z:
            table = NeighbourTable(own_id=-1, stale_after_s=2.0)
            target = TargetWatch()
            with table.attached(z, FLEET), target.attached(z, FLEET):
                assert wait_for(lambda: (t := target.latest()) is not None and t.started, 90), (
                    (tmp_path / "agent0.log").read_text()[-2000:])
                t0 = target.latest().t0  # type: ignore[union-attr]

                def goal_errors() -> np.ndarray:
                    states = {s.agent_id: s for s in table.present()}
                    errs = []
                    for i in range(N):
                        s = states.get(i)
                        if s is None:  # not heard within stale_after_s: not in its slot (yet)
                            errs.append(math.inf)
                            continue
                        g = goal_kinematics(target_state(mission.target, [s.t - t0]), mission.formation.offsets())
                        errs.append(float(np.linalg.norm(s.x - g.g[0, i])))
                    return np.array(errs)

                e_start = goal_errors()
                assert wait_for(lambda: bool(np.all(goal_errors() < np.minimum(0.5 * e_start, 2.0))), 30), (
                    e_start, goal_errors())
                # garbage on every key the agents read: they keep flying, keep offboard, and say why they drop it
                near0 = keys.cell_of(table.last_states()[0].x, mission.law.rho)  # a cell agent 0 hears
                with zenoh.open(session.client_config(router)) as junk:
                    bad = [b"", b"\x00" * 7, os.urandom(codec.AGENT_SIZE), os.urandom(codec.TARGET_SIZE),
                           codec.encode_agent(codec.AgentState(5, 1.0, np.zeros(3), np.zeros(3)))]
                    for _ in range(60):
                        for payload in bad:
                            for key in (keys.agent_state(FLEET, near0, 1), keys.agent_state(FLEET, near0, 9),
                                        keys.target_state(FLEET)):
                                junk.put(key, payload)
                        time.sleep(0.005)
                time.sleep(0.5)
                assert all(p.poll() is None for p in procs.values()), {k: p.poll() for k, p in procs.items()}
                assert table.present_ids() == [0, 1, 2]
                assert all(watch_modes.modes.get(i + 1) == OFFBOARD for i in range(N)), watch_modes.modes
                assert np.all(goal_errors() < np.minimum(0.5 * e_start, 2.0))
                assert "malformed payload" in (tmp_path / "agent0.log").read_text()
                # a killed agent: gone from the table through its liveliness token (withdrawn ~10 ms after a crash;
                # not the 0.5 s staleness: last_states() keeps stale ones), its vehicle returns (offboard-loss
                # failsafe, as PX4). No wall-clock bound here: how soon is test_zenoh_bus.py's, with a fake clock.
                procs["agent1"].send_signal(signal.SIGKILL)
                assert wait_for(lambda: 1 not in table.last_states() and 1 not in table.present_ids(), 10.0)
                assert wait_for(lambda: watch_modes.modes.get(2) == RTL, 5.0), watch_modes.modes
                # a frozen agent (SIGSTOP): gone too (staleness, then its lease), and its vehicle returns
                procs["agent2"].send_signal(signal.SIGSTOP)
                assert wait_for(lambda: 2 not in table.present_ids(), 10.0)
                assert wait_for(lambda: watch_modes.modes.get(3) == RTL, 5.0), watch_modes.modes
                assert watch_modes.modes.get(1) == OFFBOARD  # the surviving agent still flies
                procs["agent2"].send_signal(signal.SIGKILL)
                # a lost vehicle link (the whole SITL frozen): the agent notices and sends nothing until it is back
                log0 = tmp_path / "agent0.log"
                procs["sitl"].send_signal(signal.SIGSTOP)
                assert wait_for(lambda: "vehicle link lost" in log0.read_text(), 3.0)
                procs["sitl"].send_signal(signal.SIGCONT)
                assert wait_for(lambda: "vehicle link back" in log0.read_text(), 3.0)
                assert procs["agent0"].poll() is None
                # the survivor saw both leave through liveliness or staleness
                assert wait_for(lambda: "neighbour 1 gone" in (tmp_path / "agent0.log").read_text(), 3.0)
    finally:
        if watch_modes is not None:
            watch_modes.close()
        stop_all(procs.values())


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(150)
def test_agent_named_timeouts_against_the_sitl(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Only the agents' thresholds are perturbed: agent 0 gives OFFBOARD 0.5 s (less than the 1.3 s setpoint stream
    PX4 wants first) and gives up with OFFBOARD_REFUSED; agent 1 gives a 20 m take-off 6 s (PX4 leaves the ground
    3.5-4.5 s after NAV_TAKEOFF, then climbs at 1.5 m/s), goes on airborne and reaches READY."""
    import logging

    from flycam_sitl.apps.agent.agent import Agent, AgentConfig
    from flycam_sitl.apps.agent.phases import ExitCode, Phase

    caplog.set_level(logging.INFO, logger="flycam_sitl.agent")
    base, api, gcsl, gcs = free_udp_block(2), free_udp_block(2), free_udp_block(2), free_udp_block(1)
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    mission = load_mission(MISSION)
    sitl = spawn_cli(["sitl", "--vehicles", "2", "--base-port", str(base), "--gcs-port", str(gcs),
                      "--api-local-base", str(api), "--gcs-local-base", str(gcsl), "--speed", str(SPEED),
                      "--airframe", str(mission.airframe_path)], tmp_path / "sitl.log")  # fmt: skip
    codes: dict[int, int] = {}
    try:
        with zenoh.open(session.router_config(router)) as z:
            agents = [
                Agent(AgentConfig(agent_id=0, mavlink_url=f"udpin:127.0.0.1:{base}", mission=mission, fleet="tmo",
                                  local_origin=(0.0, 0.0, 0.0), offboard_timeout_s=0.5), z),
                Agent(AgentConfig(agent_id=1, mavlink_url=f"udpin:127.0.0.1:{base + 1}", mission=mission,
                                  fleet="tmo", local_origin=(0.0, 3.0, 0.0), takeoff_altitude=20.0,
                                  takeoff_timeout_s=6.0), z),
            ]  # fmt: skip

            def fly(a: Agent) -> None:
                codes[a.cfg.agent_id] = a.run(handle_signals=False)

            threads = [threading.Thread(target=fly, args=(a,), daemon=True) for a in agents]
            for t in threads:
                t.start()
            assert wait_for(lambda: 0 in codes and agents[1].phase is Phase.READY, 100), caplog.text[-3000:]
            agents[1].stop = True
            for t in threads:
                t.join(20)
    finally:
        sitl.send_signal(signal.SIGTERM)
        sitl.wait(20)
    assert codes == {0: ExitCode.OFFBOARD_REFUSED, 1: ExitCode.OK}, caplog.text[-3000:]
    text = caplog.text
    assert "agent 0: waited" in text and "for OFFBOARD in the heartbeat; last seen: alt=" in text
    assert "outcome: give up (exit OFFBOARD_REFUSED)" in text
    climb = [r.getMessage() for r in caplog.records if r.getMessage().startswith("agent 1: waited")]
    assert len(climb) == 1 and "for take-off to 20.0 m" in climb[0] and climb[0].endswith("outcome: go on"), climb
    alt = float(climb[0].split("alt=")[1].split(" m")[0])
    assert 0.5 < alt < 20.0 - 6.0  # airborne, far from done: the timeout, not a completion signal, moved it on
