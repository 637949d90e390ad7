"""Multi-agent hosts (``flycam-sitl agent --id 0,1``: several agents, one zenoh session) and a stand-alone agent fly
vehicles of one ``flycam-sitl sitl`` and see each other (liveliness and state); killing a host removes all of its
agents from a neighbour table within 1 s; SIGTERM stops a host's agents cleanly. Real SITL, real zenoh sessions on
tcp/127.0.0.1, multicast off."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pytest
import zenoh
from proc_helpers import spawn_cli, stop_all, wait_for

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.adapters.zenoh_bus import keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"
FLEET = "hosttest"
N = 5






def _alive_tokens(z: zenoh.Session) -> set[int]:
    ids = set()
    for reply in z.liveliness().get(keys.agent_alive_all(FLEET), timeout=1.0):
        if reply.ok is not None:
            i = keys.agent_id_from_key(str(reply.ok.key_expr))
            if i is not None:
                ids.add(i)
    return ids


def _saw(log: Path, agent: int, neighbours: list[int]) -> bool:
    """The agent's status line listed exactly these neighbours (from its own table: their states are fresh)."""
    want = f"agent {agent}: t="
    return any(want in line and f"neighbours={neighbours} rejected=" in line for line in log.read_text().splitlines())


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(120)
def test_hosted_and_standalone_agents_see_each_other_and_host_kill(tmp_path: Path, sitl) -> None:
    fleet = sitl(vehicles=N, speed=2.0, airframe=load_mission(MISSION).airframe_path)  # the test kit's fixture
    base = fleet.api_port(0)
    # the router lives in this process: its own liveliness answers do not wait on another loaded process
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "z.json5", router)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    common = ["--mission", str(MISSION), "--zenoh", str(zfile), "--fleet", FLEET, "--takeoff-alt", "3"]
    host_log, solo_log = tmp_path / "host.log", tmp_path / "agent2.log"
    try:
        # agents 0 and 1 in one host process (template URL, sysid template), agent 2 stand-alone
        procs["host"] = spawn_cli(["agent", "--id", "0,1", "--mavlink", f"udpin:127.0.0.1:{{{base}+i}}",
                                "--sysid", "{1+i}", *common], host_log)
        procs["solo"] = spawn_cli(["agent", "--id", "2", "--mavlink", f"udpin:127.0.0.1:{base + 2}", "--sysid", "3",
                                *common], solo_log)
        # a second host (agents 3, 4; URL list), stopped with SIGTERM at the end
        host2_log = tmp_path / "host2.log"
        procs["host2"] = spawn_cli(["agent", "--id", "3-4", "--mavlink", f"udpin:127.0.0.1:{base + 3},"
                                 f"udpin:127.0.0.1:{base + 4}", "--sysid", "4,5", *common], host2_log)
        with zenoh.open(session.router_config(router)) as z:
            table = NeighbourTable(own_id=-1, stale_after_s=0.5)
            with table.attached(z, FLEET):
                assert wait_for(lambda: table.present_ids() == [0, 1, 2, 3, 4], 60), (
                    table.present_ids(), host_log.read_text()[-2000:])
                assert _alive_tokens(z) == {0, 1, 2, 3, 4}
                # each agent's own table holds the other two: the host's agents see each other (same session) and
                # the stand-alone one, and the stand-alone agent sees both hosted agents (status line every 5 s)
                def all_saw() -> bool:
                    return (_saw(host_log, 0, [1, 2, 3, 4]) and _saw(host_log, 1, [0, 2, 3, 4])
                            and _saw(solo_log, 2, [0, 1, 3, 4])
                            # agent 0 is 12 m from agent 4 (the spawn row is 3 m apart): beyond rho = 8 m, so agent
                            # 4 hears it only while its cell is within reach of agent 4's (docs/zenoh.md)
                            and (_saw(host2_log, 4, [0, 1, 2, 3]) or _saw(host2_log, 4, [1, 2, 3])))

                assert wait_for(all_saw, 30, 0.2), (host_log.read_text()[-3000:], solo_log.read_text()[-1500:])
                solo = solo_log.read_text()
                assert "neighbour 0 alive" in solo and "neighbour 1 alive" in solo
                assert "neighbour 2 alive" in host_log.read_text()
                assert all(p.poll() is None for p in procs.values()), {k: p.poll() for k, p in procs.items()}
                assert fleet.running()
                # kill the host: both of its agents leave the table through liveliness (one transport closes), not
                # through staleness: last_states() keeps stale agents, not withdrawn ones
                procs["host"].send_signal(signal.SIGKILL)
                assert wait_for(lambda: sorted(table.last_states()) == [2, 3, 4], 10.0), sorted(table.last_states())
                assert wait_for(lambda: table.present_ids() == [2, 3, 4], 10.0), table.present_ids()
                assert _alive_tokens(z) == {2, 3, 4}
                # the stand-alone agent saw both go, and keeps flying
                assert wait_for(lambda: all(f"neighbour {i} gone" in solo_log.read_text() for i in (0, 1)), 3.0)
                assert procs["solo"].poll() is None
                assert table.present_ids() == [2, 3, 4]
                # SIGTERM: every agent of the second host hands its vehicle to Hold and the host exits 0
                procs["host2"].send_signal(signal.SIGTERM)
                assert procs["host2"].wait(15) == 0, host2_log.read_text()[-2000:]
                text = host2_log.read_text()
                assert "agent 3: finished with code 0" in text and "agent 4: finished with code 0" in text, text
                assert "abandoned" not in text and "Traceback" not in text
                assert wait_for(lambda: table.present_ids() == [2], 10.0), table.present_ids()
    finally:
        stop_all(procs.values())


@pytest.mark.timeout(60)
def test_host_stops_on_sigterm_while_connecting(tmp_path: Path) -> None:
    """No vehicles answer: SIGTERM ends the host (both agents still connecting) at once with code 0, and its session
    (a real client of a real router) is closed."""
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "z.json5", router)
    ports = free_udp_block(2)
    log = tmp_path / "host.log"
    p = spawn_cli(["agent", "--id", "0-1", "--mavlink", f"udpin:127.0.0.1:{ports},udpin:127.0.0.1:{ports + 1}",
                "--mission", str(MISSION), "--zenoh", str(zfile), "--fleet", FLEET], log)
    try:
        with zenoh.open(session.router_config(router)):
            assert wait_for(lambda: log.read_text().count("waiting for a vehicle") == 2, 30), log.read_text()
            p.send_signal(signal.SIGTERM)
            assert p.wait(5) == 0, log.read_text()
        text = log.read_text()
        assert "host: 2 agents [0, 1]" in text and text.count("abandoned (still connecting)") == 2, text
        assert "Traceback" not in text
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
