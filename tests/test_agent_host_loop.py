"""A multi-agent host's one I/O loop: the law steps of a wake-up in one batched call send, byte for byte, what each
agent's own step sends; the loop ticks flying agents and hands them back to their threads for what may wait."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from link_helpers import peer_link as _peer_link
from pymavlink.dialects.v20 import common as mavlink
from scripted_vehicle import ScriptedVehicle

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.zenoh_bus import codec, keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable
from flycam_sitl.apps.agent.host_batch import BatchedSetpoints, TickBatch
from flycam_sitl.apps.agent.setpoints import Setpoints

ROOT = Path(__file__).resolve().parents[1]
MISSION = load_mission(ROOT / "mission" / "fc6_straight.toml")


def _telemetry(link: VehicleLink, i: int) -> None:
    rng = np.random.default_rng(10 + i)
    tm = link.tm
    tm.t, tm.x, tm.v = 3.0 + 0.01 * i, rng.normal(0, 4, 3), rng.normal(0, 1, 3)
    q = rng.normal(0, 1, 4)
    tm.q = q / np.linalg.norm(q)


def _table(i: int) -> NeighbourTable:
    """Agent i's table holding two neighbours near it (one within rho)."""
    table = NeighbourTable(own_id=i)
    for j, off in ((i + 10, (3.0, 1.0, 0.0)), (i + 20, (2.0, -2.0, 1.0))):
        x = np.array(off) + 0.5 * i
        state = codec.AgentState(agent_id=j, t=3.0, x=x, v=np.array([0.5, 0, 0]), q=np.array([1.0, 0, 0, 0]),
                                 flags=codec.FLAG_READY, seq=1)  # fmt: skip
        cell = keys.cell_of(x, MISSION.law.rho)
        assert table.offer(keys.agent_state("t", cell, j), codec.encode_agent(state)) is not None
    return table


TARGET = codec.TargetState(t=2.9, x=np.array([1.0, 2.0, 0.0]), v=np.array([2.0, 0.0, 0.0]), a=np.zeros(3),
                           q=np.array([1.0, 0, 0, 0]), omega=np.zeros(3), size=np.array([4.0, 2.0, 1.5]), t0=1.0,
                           flags=codec.TARGET_STARTED)  # fmt: skip


def _setpoints(i: int, kind: str) -> Setpoints:
    sp = Setpoints(MISSION, i, np.random.default_rng([MISSION.seed, i]), kind, accel_lead_s=0.02)
    sp.origin = np.array([0.5, -0.25, 0.0])
    return sp


@pytest.mark.parametrize("kind", ["va", "pva"])
def test_a_batched_wakeup_sends_byte_for_byte_what_each_agents_own_step_sends(kind: str) -> None:
    n = 4
    batch = TickBatch(MISSION.law)
    with _peer_link() as (l0, r0), _peer_link() as (l1, r1), _peer_link() as (l2, r2), _peer_link() as (l3, r3), \
            _peer_link() as (m0, s0), _peer_link() as (m1, s1), _peer_link() as (m2, s2), \
            _peer_link() as (m3, s3):  # fmt: skip
        own, batched = [(l0, r0), (l1, r1), (l2, r2), (l3, r3)], [(m0, s0), (m1, s1), (m2, s2), (m3, s3)]
        hosted, owns = [], [_setpoints(i, kind) for i in range(n)]
        for i in range(n):
            for link, _ in (own[i], batched[i]):
                _telemetry(link, i)
            owns[i].formation(own[i][0], _table(i), TARGET)  # the stand-alone agent's own step
            sp = BatchedSetpoints.like(_setpoints(i, kind), key=i)
            sp.batch = batch
            sp.formation(batched[i][0], _table(i), TARGET)  # posted, not sent
            hosted.append(sp)
        assert len(batch) == n
        assert batch.run() == {}
        assert (batch.calls, batch.rows, len(batch)) == (1, n, 0)
        for i in range(n):
            mine, theirs = own[i][1].recv(512), batched[i][1].recv(512)
            assert mine == theirs  # the same SET_POSITION_TARGET_LOCAL_NED, byte for byte (same seq, same values)
            msg = mavlink.MAVLink(None).decode(bytearray(theirs))
            assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
            assert hosted[i].hold_x is None  # the send's bookkeeping ran on the hosted setpoints
        # and the next step of the same agents: the acceleration lead uses the previous sent step on both paths
        for i in range(n):
            for link, _ in (own[i], batched[i]):
                link.tm.t += 0.04
        for i in range(n):
            owns[i].formation(own[i][0], _table(i), TARGET)
            hosted[i].formation(batched[i][0], _table(i), TARGET)
        assert batch.run() == {}
        assert batch.calls == 2
        for i in range(n):
            assert own[i][1].recv(512) == batched[i][1].recv(512)


def test_a_failed_batch_fails_every_agent_of_it_and_sends_nothing() -> None:
    batch = TickBatch(MISSION.law)
    with _peer_link() as (l0, r0), _peer_link() as (l1, r1):
        sps = [BatchedSetpoints.like(_setpoints(i, "va"), key=i) for i in range(2)]
        for i, (sp, link) in enumerate(zip(sps, (l0, l1), strict=True)):
            _telemetry(link, i)
            sp.batch = batch
        sps[0].formation(l0, _table(0), TARGET)
        inp = sps[1].law_input(l1, _table(1), TARGET)
        batch.post(1, sps[1], l1, dataclasses.replace(inp, x=np.zeros((1, 1, 2))))  # a position of the wrong shape
        failed = batch.run()
        assert sorted(failed) == [0, 1] and failed[0] is failed[1]
        assert (batch.calls, batch.rows) == (0, 0)
        for r in (r0, r1):
            r.settimeout(0.2)
            with pytest.raises(TimeoutError):
                r.recv(512)


def test_a_failed_send_fails_only_its_agent() -> None:
    batch = TickBatch(MISSION.law)
    with _peer_link() as (l0, r0), _peer_link() as (l1, r1):
        sps = [BatchedSetpoints.like(_setpoints(i, "pva"), key=i) for i in range(2)]
        for i, (sp, link) in enumerate(zip(sps, (l0, l1), strict=True)):
            _telemetry(link, i)
            sp.batch = batch
            sp.formation(link, _table(i), TARGET)
        sps[1].origin = np.array([np.nan, 0.0, 0.0])  # its position setpoint goes non-finite: refused
        failed = batch.run()
        assert list(failed) == [1] and "non-finite" in str(failed[1])
        assert batch.rows == 2
        assert mavlink.MAVLink(None).decode(bytearray(r0.recv(512))).get_type() == "SET_POSITION_TARGET_LOCAL_NED"


def test_batched_setpoints_without_a_batch_are_the_agents_own_call() -> None:
    with _peer_link() as (l0, r0), _peer_link() as (l1, r1):
        for link in (l0, l1):
            _telemetry(link, 0)
        _setpoints(0, "va").formation(l0, _table(0), TARGET)
        BatchedSetpoints.like(_setpoints(0, "va"), key=0).formation(l1, _table(0), TARGET)
        assert r0.recv(512) == r1.recv(512)


def _start_hosted(z: Any, feeds: Any, loop: Any, base: int, n: int, codes: dict[int, int],
                  errors: dict[int, BaseException]) -> tuple[list[Any], list[threading.Thread]]:  # fmt: skip
    """n hosted agents on ``loop``, each on its own thread from READY on (as after its start-up); what a thread
    raised is in ``errors`` (the waits' messages show it)."""
    from flycam_sitl.apps.agent.agent import Agent, AgentConfig
    from flycam_sitl.apps.agent.connect import wait_team_clock
    from flycam_sitl.apps.agent.phases import Phase

    agents = [Agent(AgentConfig(i, f"udpin:127.0.0.1:{base + i}", MISSION, "loop", sysid=i + 1,
                                local_origin=(0.0, 3.0 * i, 0.0)), z, feeds) for i in range(n)]  # fmt: skip

    def fly(a: Agent) -> None:
        try:
            with VehicleLink(a.cfg.mavlink_url, a.cfg.sysid) as link:
                link.wait_vehicle(20.0)
                # as Agent.run: on the team clock before the first tick (the scripted vehicle sends UTC)
                if not wait_team_clock(link, a.cfg.agent_id, 20.0):
                    raise TimeoutError("no SYSTEM_TIME with a UTC from the scripted vehicle")
                a.origin = np.array(a.cfg.local_origin)
                a.phase, a.loop = Phase.READY, loop
                a.setpoints = BatchedSetpoints.like(a.setpoints, a.cfg.agent_id)
                codes[a.cfg.agent_id] = a._loop(link)
        except BaseException as exc:
            errors[a.cfg.agent_id] = exc
            raise

    threads = [threading.Thread(target=fly, args=(a,), daemon=True) for a in agents]
    for th in threads:
        th.start()
    return agents, threads


@pytest.mark.timeout(90)
def test_the_loop_flies_ready_agents_and_hands_them_back_to_stop_or_leave(tmp_path: Path) -> None:
    """Two agents in READY (no target: holding) are ticked by the host's loop, not their threads; a stopped agent
    goes back to its thread, which commands Hold and exits 0; a vehicle leaving OFFBOARD ends its agent with
    LEFT_OFFBOARD (no Hold) while the other stays on the loop."""
    from proc_helpers import wait_for

    from flycam_sitl.adapters.ports import free_udp_block
    from flycam_sitl.apps.agent.host_loop import HostLoop
    from flycam_sitl.apps.agent.phases import ExitCode
    from flycam_sitl.apps.agent.shared_bus import SharedFeeds

    base = free_udp_block(2)
    codes: dict[int, int] = {}
    errors: dict[int, BaseException] = {}
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    feeds = SharedFeeds([0, 1], rho=MISSION.law.rho)
    with zenoh.open(session.router_config(router)) as z, feeds.attached(z, "loop"), \
            ScriptedVehicle(base, 1) as v0, ScriptedVehicle(base + 1, 2) as v1:  # fmt: skip
        loop = HostLoop(MISSION.law).start()
        agents, threads = _start_hosted(z, feeds, loop, base, 2, codes, errors)
        assert wait_for(lambda: len(loop._served) == 2 and all(a.ticks > 50 for a in agents), 30), \
            (loop._served, [a.ticks for a in agents], errors)  # fmt: skip
        assert loop.wakeups > 0
        assert wait_for(lambda: all("SET_POSITION_TARGET_LOCAL_NED" in v.heard for v in (v0, v1)), 10)
        assert all(th.is_alive() for th in threads)  # parked in serve() while the loop ticks them
        assert wait_for(lambda: feeds.table(1).present_ids() == [0], 10)  # they publish: hosted agents see each other
        agents[0].stop = True
        threads[0].join(20)
        assert not threads[0].is_alive() and codes[0] == ExitCode.OK
        assert "COMMAND_LONG" in v0.heard  # its own thread commanded Hold (DO_SET_MODE), as a stand-alone agent does
        assert list(loop._served) == [1]
        ticks = agents[1].ticks
        assert wait_for(lambda: agents[1].ticks > ticks + 10, 10)  # the other one still flies on the loop
        v1.custom_mode = (4 << 16) | (3 << 24)  # AUTO.LOITER: the vehicle left OFFBOARD (a pilot, a failsafe)
        threads[1].join(20)
        assert not threads[1].is_alive() and codes[1] == ExitCode.LEFT_OFFBOARD
        assert loop._served == {}
        loop.close()


def test_a_hosts_subscriptions_are_the_union_of_its_agents_cells_as_they_fly() -> None:
    """The host counts the agents needing each cell instead of re-building the union on every move: after any walk
    of its agents (and for agents that followed before the subscriptions existed) it hears exactly the union."""
    from flycam_sitl.apps.agent.shared_bus import SharedFeeds

    rng = np.random.default_rng(4)
    feeds = SharedFeeds([0, 1, 2], rho=8.0)
    pos = {i: rng.normal(0, 10, 3) for i in range(3)}
    feeds.follow(0, pos[0])  # before attaching
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    with zenoh.open(session.router_config(router)) as z, feeds.attached(z, "union"):
        assert feeds._subs is not None
        for step in range(300):
            i = step % 3
            pos[i] = pos[i] + rng.normal(0, 1.5, 3)
            feeds.follow(i, pos[i])
            union = set().union(*feeds._wants.values())
            assert feeds._subs.cells == union and set(feeds._needed) == union
            assert all(k == sum(c in w for w in feeds._wants.values()) for c, k in feeds._needed.items())
        assert len(feeds._subs.cells) > 20


@pytest.mark.timeout(90)
def test_a_reboot_goes_back_to_the_agents_thread_and_the_agent_comes_back_to_the_loop() -> None:
    """The vehicle's boot time goes back: the loop hands the agent back (it may wait there), its thread asks for the
    streams again and takes the still-flying vehicle back into OFFBOARD, then READY is ticked by the loop again."""
    from proc_helpers import wait_for

    from flycam_sitl.adapters.ports import free_udp_block
    from flycam_sitl.apps.agent.host_loop import HostLoop
    from flycam_sitl.apps.agent.phases import ExitCode, Phase
    from flycam_sitl.apps.agent.shared_bus import SharedFeeds

    base = free_udp_block(1)
    codes: dict[int, int] = {}
    errors: dict[int, BaseException] = {}
    feeds = SharedFeeds([0], rho=MISSION.law.rho)
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    with zenoh.open(session.router_config(router)) as z, feeds.attached(z, "loop"), ScriptedVehicle(base, 1) as v0:
        loop = HostLoop(MISSION.law).start()
        (agent,), (thread,) = _start_hosted(z, feeds, loop, base, 1, codes, errors)
        assert wait_for(lambda: list(loop._served) == [0] and agent.ticks > 20, 30), (loop._served, agent.ticks,
                                                                                       errors)  # fmt: skip
        asked = v0.heard.count("COMMAND_LONG")
        v0.t_ms = 200  # rebooted
        assert wait_for(lambda: agent.boot.reboots == 1, 10)
        assert wait_for(lambda: agent.phase is Phase.READY and list(loop._served) == [0], 30), agent.phase
        assert v0.heard.count("COMMAND_LONG") > asked + 5  # stream rates again, and DO_SET_MODE OFFBOARD
        assert thread.is_alive()
        agent.stop = True
        thread.join(20)
        assert codes[0] == ExitCode.OK
        loop.close()


@pytest.mark.timeout(120)
def test_a_link_loss_that_ends_in_rtl_is_taken_back_not_left(caplog: pytest.LogCaptureFixture) -> None:
    """The vehicle link goes silent (a cut link) and comes back with the vehicle in RTL (PX4's offboard-loss
    failsafe), its heartbeat in the datagrams that end the loss: the agent takes it back into OFFBOARD (LEFT_OFFBOARD
    is for a pilot's switch while the link is up), and is ticked by the loop in READY again."""
    import logging

    from proc_helpers import wait_for

    from flycam_sitl.adapters.mavlink.modes import MAIN_OFFBOARD
    from flycam_sitl.adapters.ports import free_udp_block
    from flycam_sitl.apps.agent.host_loop import HostLoop
    from flycam_sitl.apps.agent.phases import ExitCode, Phase
    from flycam_sitl.apps.agent.shared_bus import SharedFeeds

    base = free_udp_block(1)
    codes: dict[int, int] = {}
    errors: dict[int, BaseException] = {}
    feeds = SharedFeeds([0], rho=MISSION.law.rho)
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    with caplog.at_level(logging.INFO), zenoh.open(session.router_config(router)) as z, \
            feeds.attached(z, "loop"), ScriptedVehicle(base, 1) as v0:  # fmt: skip
        loop = HostLoop(MISSION.law).start()
        (agent,), (thread,) = _start_hosted(z, feeds, loop, base, 1, codes, errors)
        assert wait_for(lambda: list(loop._served) == [0] and agent.ticks > 20, 30), (loop._served, errors)
        v0.silent = True
        assert wait_for(lambda: "vehicle link lost" in caplog.text, 20), caplog.text[-2000:]
        v0.custom_mode = (4 << 16) | (5 << 24)  # AUTO.RTL: PX4's offboard-loss failsafe took it meanwhile
        v0.silent = False
        taken = wait_for(lambda: "taking it back into OFFBOARD" in caplog.text or codes, 20)
        assert taken, (codes, errors, caplog.text[-2000:])
        assert codes == {} and thread.is_alive(), (codes, errors)
        v0.custom_mode = MAIN_OFFBOARD << 16  # the autopilot follows the agent's DO_SET_MODE
        assert wait_for(lambda: agent.phase is Phase.READY and list(loop._served) == [0], 30), (agent.phase, errors)
        agent.stop = True
        thread.join(20)
        assert codes[0] == ExitCode.OK, (codes, errors)
        loop.close()
    assert "vehicle left OFFBOARD" not in caplog.text


def test_a_bad_sample_offered_to_every_table_of_a_host_is_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    from flycam_sitl.apps.agent.shared_bus import SharedFeeds

    feeds = SharedFeeds([0, 1, 2], rho=8.0)
    x = np.array([1.0, 2.0, -7.0])
    key = keys.agent_state("f", keys.cell_of(x, 8.0), 9)

    def payload(t: float) -> bytes:
        return codec.encode_agent(codec.AgentState(agent_id=9, t=t, x=x, v=np.zeros(3), q=np.array([1.0, 0, 0, 0]),
                                                   seq=int(t * 100)))  # fmt: skip

    with caplog.at_level(logging.WARNING):
        for table in feeds.tables.values():
            assert table.offer(key, payload(2.0)) is not None
            assert table.offer(key, payload(1.5)) is None  # older than the newest: stale
    assert [t.rejected for t in feeds.tables.values()] == [1, 1, 1]  # each table still counts its own
    assert sum("stale sample" in r.getMessage() for r in caplog.records) == 1


def test_a_hosts_mover_moves_the_subscriptions_off_the_callers_thread() -> None:
    """With a mover, follow() only records the newest position; the mover's thread catches the subscriptions up to
    the union of the agents' cells at their newest positions."""
    from proc_helpers import wait_for

    from flycam_sitl.adapters.zenoh_bus.cells import wanted_cells
    from flycam_sitl.apps.agent.shared_bus import SharedFeeds

    rng = np.random.default_rng(8)
    feeds = SharedFeeds([0, 1], rho=8.0)
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    with zenoh.open(session.router_config(router)) as z, feeds.attached(z, "mover", mover=True):
        assert feeds._mover is not None and feeds._mover.is_alive()
        pos = {i: rng.normal(0, 10, 3) for i in range(2)}
        for step in range(100):
            i = step % 2
            pos[i] = pos[i] + rng.normal(0, 2.0, 3)
            feeds.follow(i, pos[i])
        assert feeds._subs is not None

        def caught_up() -> bool:
            # at the newest position each agent followed (a step under half the margin moves nothing)
            want = {i: wanted_cells(feeds._followed[i], 8.0, 8.0, feeds._wants[i]) for i in range(2)}
            return all(feeds._wants[i] == want[i] for i in range(2)) and \
                feeds._subs is not None and feeds._subs.cells == set().union(*want.values())  # fmt: skip

        assert wait_for(caught_up, 10)
        mover = feeds._mover
    assert not mover.is_alive() and feeds._mover is None and feeds._subs is None
