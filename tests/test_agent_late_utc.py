"""A vehicle whose UTC comes after the agent (or the target) started on its boot clock (GPS time late: SYSTEM_TIME
with time_unix_usec = 0 before, as ArduPilot sends it; PX4 sends none): the clock moves ~1.8e9 s onto the team clock
under the running loop, and the agent's waits and the target's start gate move with it (client/clock.py
``moved_s``, phases.TickState, target.StartGate)."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh
from proc_helpers import wait_for
from scripted_vehicle import ScriptedVehicle

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.mavlink.client.clock import VehicleClock
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.modes import MAIN_OFFBOARD
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.adapters.zenoh_bus import codec, keys, session
from flycam_sitl.apps.agent import phases as ph
from flycam_sitl.apps.agent.agent import Agent, AgentConfig
from flycam_sitl.apps.agent.connect import wait_team_clock
from flycam_sitl.apps.agent.phases import ExitCode, Phase

ROOT = Path(__file__).resolve().parents[1]
MISSION = load_mission(ROOT / "mission" / "fc6_straight.toml")
UTC0 = 1.8e9
HOLD = (4 << 16) | (3 << 24)  # PX4 AUTO.LOITER (Hold)


def test_the_clock_counts_each_move_onto_a_fit_and_how_far() -> None:
    c = VehicleClock()
    c.update(10.0, 100.0)
    assert not c.sync(10.0, 0.0)  # no UTC yet: ignored, the clock stays on the boot clock
    assert (c.switches, c.moved_s, c.continued(10.0)) == (0, 0.0, pytest.approx(10.0))
    c.update(20.0, 110.0)
    assert c.sync(20.0, UTC0 + 5.0)  # the UTC came
    assert c.switches == 1 and c.jump_s == pytest.approx(UTC0 - 15.0, abs=1e-6) and c.moved_s == c.jump_s
    assert c.sync(21.0, UTC0 + 6.0) and c.switches == 1  # more samples of the same fit: no move
    # a reboot: the clock continues near the old fit; the new boot's first sample moves it by the arrival jitter
    c.update(21.5, 111.5)
    c.update(0.3, 113.5)
    assert c.sync(0.3, UTC0 + 8.49)  # the old fit said UTC0 + 8.5 at its arrival
    assert c.switches == 2 and abs(c.jump_s) < 0.05 and c.moved_s == pytest.approx(UTC0 - 15.0 + c.jump_s)


def test_moved_times_keep_what_each_wait_has_left() -> None:
    st = ph.TickState(next_tick=12.04, lost=ph.lost_wait(), ready=ph.ready_wait().start(11.0),
                      wait=ph.offboard_wait(30.0).start(10.0), retry_at=11.3, stream_since=10.0,
                      target_lost_since=11.5, lost_since=500.0)  # fmt: skip
    st.move_times(UTC0)
    t = UTC0 + 12.0
    assert st.wait is not None and not st.wait.expired(t) and st.wait.expired(t + 28.0)
    assert not st.ready.expired(t) and st.ready.expired(UTC0 + 11.0 + ph.READY_LOG_S)
    assert (st.next_tick, st.retry_at, st.stream_since, st.target_lost_since) == (
        UTC0 + 12.04, UTC0 + 11.3, UTC0 + 10.0, UTC0 + 11.5)  # fmt: skip
    assert st.lost_since == 500.0 and st.clock_moved_s == UTC0  # wall times stay


@pytest.mark.timeout(120)
def test_a_late_utc_expires_no_wait_of_the_running_agent(caplog: pytest.LogCaptureFixture) -> None:
    """The agent starts on its vehicle's boot clock (no UTC), re-finds it airborne and streams for OFFBOARD while
    the vehicle stays in Hold; the UTC comes: the OFFBOARD wait (30 s) neither expires at the jump nor gives up,
    the ticks go on at 1/dk, and the vehicle's OFFBOARD then takes the agent to READY, on the team clock."""
    import logging

    base = free_udp_block(1)
    codes: dict[int, int] = {}
    errors: list[BaseException] = []
    links: list[VehicleLink] = []
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    cfg = AgentConfig(0, f"udpin:127.0.0.1:{base}", MISSION, "lateutc", sysid=1, local_origin=(0.0, 0.0, 0.0))
    with caplog.at_level(logging.INFO), zenoh.open(session.router_config(router)) as z, \
            ScriptedVehicle(base, 1) as v:  # fmt: skip
        v.utc, v.custom_mode = False, HOLD
        agent = Agent(cfg, z)

        def fly(a: Agent) -> None:
            try:
                with VehicleLink(a.cfg.mavlink_url, a.cfg.sysid) as link:
                    links.append(link)
                    link.wait_vehicle(20.0)
                    assert not wait_team_clock(link, 0, 1.0)  # time_unix_usec = 0: on the boot clock
                    a.origin = np.zeros(3)
                    codes[0] = a._loop(link)
            except BaseException as exc:
                errors.append(exc)
                raise

        thread = threading.Thread(target=fly, args=(agent,), daemon=True)
        thread.start()
        assert wait_for(lambda: agent.phase is Phase.OFFBOARD and agent.ticks > 25 or errors, 30), (agent.phase,
                                                                                                    errors)  # fmt: skip
        link = links[0]
        assert not link.tm.on_team_clock and link.tm.t < 1e6
        ticks = agent.ticks
        v.utc = True  # the GPS time came
        assert wait_for(lambda: link.tm.on_team_clock or errors, 20), errors
        assert link.clock.switches == 1 and link.clock.jump_s > 1e9
        at = agent.ticks
        assert wait_for(lambda: agent.ticks > at + 50 or errors, 30), (agent.ticks, errors)  # 2 s of vehicle time
        assert agent.phase is Phase.OFFBOARD and 0 not in codes and not errors  # the 30 s wait did not expire
        assert agent.ticks - ticks < 200  # no burst of ticks to catch up 1.8e9 s
        v.custom_mode = MAIN_OFFBOARD << 16  # the autopilot switches
        assert wait_for(lambda: agent.phase is Phase.READY or errors, 30), (agent.phase, errors)
        assert link.tm.t > 1e9  # flying on the team clock
        agent.stop = True
        thread.join(20)
        assert not thread.is_alive() and codes[0] == ExitCode.OK, (codes, errors)
    said = [r.getMessage() for r in caplog.records]
    assert any("UTC came" in m and "the waits moved with it" in m for m in said), said[-20:]
    assert not any("waited" in m and "OFFBOARD in the heartbeat" in m for m in said)


@pytest.mark.timeout(150)
def test_a_late_utc_does_not_start_the_target_before_its_agents(tmp_path: Path) -> None:
    """The target's clock vehicle has no UTC within the target's wait (10 s of its time): it follows that boot
    clock; then the UTC comes: its start gate moves with the clock, so the target goes on waiting for its agent
    (not started: the start timeout of 60 s of the clock is not counted from a boot time 1.8e9 s back)."""
    port = free_udp_block(1)
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "z.json5", router)
    log = tmp_path / "target.log"
    samples: list[codec.TargetState] = []
    with zenoh.open(session.router_config(router)) as z, ScriptedVehicle(port, 1) as v:
        v.utc = False
        sub = z.declare_subscriber(keys.target_state("lt"),
                                   lambda s: samples.append(codec.decode_target(s.payload.to_bytes())))  # fmt: skip
        with open(log, "wb") as f:
            proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "target", "--mission",
                                     str(ROOT / "mission" / "fc6_straight.toml"), "--zenoh", str(zfile), "--fleet",
                                     "lt", "--clock", f"mavlink:udpin:127.0.0.1:{port}", "--wait-agents", "1",
                                     "--start-timeout", "60"], stdout=f, stderr=subprocess.STDOUT)  # fmt: skip
        try:
            assert wait_for(lambda: "boot clock" in log.read_text() and len(samples) > 10, 60), log.read_text()[-2000:]
            assert samples[-1].t < 1e6 and not samples[-1].started
            v.utc = True  # the GPS time came
            assert wait_for(lambda: "now on the team clock" in log.read_text(), 30), log.read_text()[-2000:]
            n = len(samples)
            assert wait_for(lambda: len(samples) > n + 100, 30), log.read_text()[-2000:]  # 2 s of its clock
            after = list(samples[n:])
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(15)
            sub.undeclare()
    text = log.read_text()
    assert all(s.t > 1e9 and not s.started for s in after), [(s.t, s.started) for s in after[:3]]
    assert "target: started" not in text, text[-2000:]
    assert proc.returncode == 0, text[-2000:]
