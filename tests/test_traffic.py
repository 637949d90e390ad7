"""Traffic (issue 24, item 1): a vehicle whose agent is gone stays on the bus, from its GCS link.

Units: the TrafficState codec against garbage, the keys, the reader's rules (staleness, own id, an agent's state
superseding its vehicle's traffic). Real parts: the bridge on a real SITL's GCS port (UDP) and real zenoh sessions
through a router (tcp/127.0.0.1, no scouting), and the ``flycam-sitl traffic`` command.
"""

from __future__ import annotations

import math
import random
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest
import zenoh
from proc_helpers import PATIENCE

from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.gcs_links import GcsLinks
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME
from flycam_sitl.adapters.zenoh_bus import acl, codec, keys, session
from flycam_sitl.adapters.zenoh_bus.cells import CellPublisher
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable
from flycam_sitl.apps.agent.connect import request_streams
from flycam_sitl.apps.traffic.bridge import BridgeThread, TrafficBridge
from flycam_sitl.testing.fleet import SitlFleet

ROOT = Path(__file__).resolve().parents[1]
FLEET = "traffic_test"
RHO = 8.0


def _traffic(**kw: object) -> codec.TrafficState:
    base = dict(agent_id=3, t=12.5, x=np.array([1.0, -2.0, -7.0]), v=np.array([0.1, 0.2, -3.0]),
                q=np.array([math.cos(0.3), 0.0, 0.0, math.sin(0.3)]), flags=codec.TRAFFIC_AIRBORNE, sysid=4,
                autopilot=12, seq=8)  # fmt: skip
    base.update(kw)
    return codec.TrafficState(**base)  # type: ignore[arg-type]


def _wait(pred: Callable[[], bool], timeout: float, what: Callable[[], object]) -> None:
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, f"timed out after {timeout:g} s; last seen: {what()}"
        time.sleep(0.02)


# ------------------------------------------------------------------------------------------------ codec and keys
def test_traffic_round_trip() -> None:
    s = _traffic()
    buf = codec.encode_traffic(s)
    assert len(buf) == codec.TRAFFIC_SIZE == 86
    d = codec.decode_traffic(buf)
    assert (d.agent_id, d.t, d.flags, d.sysid, d.autopilot, d.seq) == (3, 12.5, codec.TRAFFIC_AIRBORNE, 4, 12, 8)
    np.testing.assert_array_equal(d.x, s.x)
    np.testing.assert_array_equal(d.v, s.v)
    np.testing.assert_allclose(d.q, s.q, atol=1e-7)
    assert d.airborne
    # a stamp on the team clock (UTC, as the agents stamp) travels to the microsecond; past the codec's range: refused
    utc = 1798171527.671234
    assert codec.decode_traffic(codec.encode_traffic(_traffic(t=utc))).t == utc
    with pytest.raises(codec.PayloadError, match="out-of-range time"):
        codec.encode_traffic(_traffic(t=5e9))


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda b: b[:-1], "bytes"),
        (lambda b: b + b"\0", "bytes"),
        (lambda b: b"", "shorter"),
        (lambda b: b"FX" + b[2:], "magic"),
        (lambda b: b[:2] + bytes([9]) + b[3:], "version"),
        (lambda b: b[:3] + bytes([codec.KIND_AGENT]) + b[4:], "kind"),
        (lambda b: b[:8] + struct.pack("<d", math.nan) + b[16:], "non-finite"),
        (lambda b: b[:8] + struct.pack("<d", -0.5) + b[16:], "negative time"),
        (lambda b: b[:22] + struct.pack("<d", math.inf) + b[30:], "non-finite"),  # x[0]
        (lambda b: b[:46] + struct.pack("<d", -1e12) + b[54:], "out-of-range"),  # v[0]
        (lambda b: b[:70] + struct.pack("<4f", 0.0, 0.0, 0.0, 0.0), "quaternion"),
        (lambda b: b[:70] + struct.pack("<4f", math.nan, 0.0, 0.0, 1.0), "non-finite"),
    ],
)
def test_traffic_rejects(mutate, reason) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(codec.PayloadError, match=reason):
        codec.decode_traffic(mutate(codec.encode_traffic(_traffic())))


def test_traffic_and_agent_payloads_do_not_cross() -> None:
    agent = codec.encode_agent(codec.AgentState(3, 1.0, np.zeros(3), np.zeros(3)))
    with pytest.raises(codec.PayloadError, match="kind"):
        codec.decode_traffic(agent)
    with pytest.raises(codec.PayloadError, match="kind"):
        codec.decode_agent(codec.encode_traffic(_traffic()))


def test_random_garbage_never_decodes_to_a_nonfinite_traffic_state() -> None:
    rng = random.Random(24)
    good = codec.encode_traffic(_traffic())
    decoded = 0
    for _ in range(5000):
        b = bytearray(good)
        for _ in range(rng.randint(1, 6)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        try:
            d = codec.decode_traffic(bytes(b))
        except codec.PayloadError:
            continue
        decoded += 1
        assert np.all(np.isfinite(np.r_[d.x, d.v, d.q, d.t])) and np.all(np.abs(d.x) <= codec.MAX_ABS) and d.t >= 0
    assert decoded < 5000
    for n in range(0, 200, 7):  # random bytes of every length: never an exception other than PayloadError
        with pytest.raises(codec.PayloadError):
            codec.decode_traffic(bytes(rng.randrange(256) for _ in range(n)))


def test_encode_traffic_refuses_bad_values() -> None:
    with pytest.raises(codec.PayloadError):
        codec.encode_traffic(_traffic(v=np.array([0.0, math.inf, 0.0])))
    with pytest.raises(ValueError, match="sysid"):
        codec.encode_traffic(_traffic(sysid=256))
    with pytest.raises(ValueError, match="agent_id"):
        codec.encode_traffic(_traffic(agent_id=-1))


def test_traffic_keys() -> None:
    k = keys.traffic_state("fc6", (2, -1, -1), 5)
    assert k == "flycam/fc6/cell/2/-1/-1/traffic/5"
    assert keys.parse_traffic_key(k) == (5, (2, -1, -1))
    assert keys.parse_agent_key(k) is None  # traffic is never an agent's state
    assert keys.parse_traffic_key(keys.agent_state("fc6", (2, -1, -1), 5)) is None
    assert keys.parse_traffic_key("@flycam/fc6/alive/cell/0/0/0/traffic/5") is None  # traffic has no tokens
    for bad in ("flycam/fc6/cell/0/0/x/traffic/3", "flycam/fc6/cell/0/0/0/traffic/-3", "flycam/fc6/traffic/3"):
        assert keys.parse_traffic_key(bad) is None, bad
    cell_keys = zenoh.KeyExpr(keys.cell_states_in("fc6", (2, -1, -1)))
    assert cell_keys.intersects(zenoh.KeyExpr(k))
    assert cell_keys.intersects(zenoh.KeyExpr(keys.agent_state("fc6", (2, -1, -1), 5)))
    assert zenoh.KeyExpr(keys.traffic_state_all("fc6")).intersects(zenoh.KeyExpr(k))
    assert not zenoh.KeyExpr(keys.agent_state_all("fc6")).intersects(zenoh.KeyExpr(k))


def test_acl_gives_the_bridge_its_own_key_space_only() -> None:
    rules = {r.id: r for r in acl.acl_for_mission("fc6", 6).rules}
    assert rules["publish traffic"].key_exprs == (keys.traffic_state_all("fc6"),)
    assert "token traffic" not in rules  # the bridge declares no token
    for i in range(6):  # no agent may publish traffic
        assert all(not zenoh.KeyExpr(e).intersects(zenoh.KeyExpr(keys.traffic_state_all("fc6")))
                   for e in rules[f"publish agent{i}"].key_exprs)  # fmt: skip


def test_gcs_fast_read_matches_pymavlink_or_declines() -> None:
    """read_frames: the HEARTBEAT and GLOBAL_POSITION_INT of a datagram, field for field what pymavlink decodes, the
    other frames skipped; a datagram with anything invalid (truncated, corrupted, junk, signed) is declined."""
    from pymavlink.dialects.v20 import common as mavlink

    from flycam_sitl.adapters.mavlink.client.gcs_links import read_frames

    rng = random.Random(7)
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)

    def frames() -> list[bytes]:
        return [mavlink.MAVLink_heartbeat_message(2, 12, rng.randrange(256), rng.randrange(2**32), 4, 3).pack(mav),
                mavlink.MAVLink_global_position_int_message(rng.randrange(2**32), rng.randrange(-2**31, 2**31),
                                                            rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31),
                                                            rng.randrange(-2**31, 2**31), rng.randrange(-2**15, 2**15),
                                                            0, -3, rng.randrange(2**16)).pack(mav),
                mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav),
                mavlink.MAVLink_sys_status_message(1, 1, 1, 500, 12000, -1, 80, 0, 0, 0, 0, 0, 0).pack(mav),
                ]  # fmt: skip

    declined = 0
    for _ in range(400):
        data = b"".join(rng.sample(frames(), rng.randint(1, 4)))
        if rng.random() < 0.5:
            b = bytearray(data)
            for _ in range(rng.randint(1, 3)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b[: rng.randint(1, len(b))]) if rng.random() < 0.3 else bytes(b)
        got = read_frames(data)
        ref = mavlink.MAVLink(None)
        ref.robust_parsing = True
        want = [m for m in (ref.parse_buffer(data) or []) if m.get_type() in ("HEARTBEAT", "GLOBAL_POSITION_INT")]
        if got is None:
            declined += 1
            continue
        assert [g[0] for g in got] == [m.get_type() for m in want]
        for (_kind, src, comp, fields), m in zip(got, want, strict=True):
            assert (src, comp) == (m.get_srcSystem(), m.get_srcComponent())
            assert {k: getattr(fields, k) for k in m.fieldnames} == {k: getattr(m, k) for k in m.fieldnames}
    assert 100 < declined < 400  # the intact datagrams are read, the damaged ones declined
    signer = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing = bytes(32), True
    assert read_frames(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(signer)) is None


# ------------------------------------------------------------------------------------------------ the reader
class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _tkey(i: int, cell: keys.Cell = (0, 0, -1)) -> str:
    return keys.traffic_state(FLEET, cell, i)


def test_reader_keeps_traffic_under_the_staleness_rules_of_neighbours() -> None:
    clock = Clock()
    table = NeighbourTable(own_id=0, clock=clock)
    assert table.offer_traffic(_tkey(3), codec.encode_traffic(_traffic(t=10.0))) is not None
    assert [s.agent_id for s in table.traffic(now_sim=10.2)] == [3]
    assert table.present() == []  # traffic is not a neighbour agent (no formation slot): only an obstacle
    assert [s.agent_id for s in table.obstacles(now_sim=10.2)] == [3]
    assert table.traffic(now_sim=11.5) == []  # lags the reader's own time by more than max_lag_s
    clock.now += 0.6
    assert table.traffic(now_sim=10.2) == []  # no sample for 0.6 s of wall time: stale
    # a newer sample brings it back; an older one than a fresh sample is refused (replay)
    assert table.offer_traffic(_tkey(3), codec.encode_traffic(_traffic(t=10.5))) is not None
    assert table.offer_traffic(_tkey(3), codec.encode_traffic(_traffic(t=10.4))) is None
    assert [s.t for s in table.traffic(now_sim=10.5)] == [10.5]
    # a restarted bridge (older stamps) is accepted once the old sample is stale
    clock.now += 0.6
    assert table.offer_traffic(_tkey(3), codec.encode_traffic(_traffic(t=2.0))) is not None


def test_reader_rejects_bad_traffic_and_ignores_its_own_vehicle() -> None:
    table = NeighbourTable(own_id=3, clock=Clock())
    assert table.offer_traffic(_tkey(3), codec.encode_traffic(_traffic(agent_id=3))) is None  # itself
    assert table.rejected == 0 and table.traffic() == []
    assert table.offer_traffic(_tkey(4), codec.encode_traffic(_traffic(agent_id=5))) is None  # id != key
    assert table.offer_traffic(_tkey(4), b"FZ\x01\x03garbage") is None
    assert table.offer_traffic(_tkey(4), codec.encode_agent(codec.AgentState(4, 1.0, np.zeros(3), np.zeros(3))))\
        is None  # fmt: skip
    assert table.rejected == 3 and table.traffic() == []
    ok = table.offer_traffic(_tkey(4), codec.encode_traffic(_traffic(agent_id=4)))
    assert ok is not None and np.all(np.isfinite(ok.x))


def test_an_agents_own_state_supersedes_its_vehicles_traffic() -> None:
    clock = Clock()
    table = NeighbourTable(own_id=0, clock=clock)
    cell = (0, 0, -1)
    table.token(2, cell, True)
    table.offer(keys.agent_state(FLEET, cell, 2), codec.encode_agent(codec.AgentState(2, 10.0, np.zeros(3),
                                                                                      np.zeros(3))))  # fmt: skip
    table.offer_traffic(_tkey(2, cell), codec.encode_traffic(_traffic(agent_id=2, t=10.0)))
    table.offer_traffic(_tkey(5, cell), codec.encode_traffic(_traffic(agent_id=5, t=10.0)))
    got = table.obstacles(now_sim=10.0)
    assert [(type(s).__name__, s.agent_id) for s in got] == [("AgentState", 2), ("TrafficState", 5)]
    table.token(2, cell, False)  # agent 2 dies: its vehicle counts as traffic at once
    assert [(type(s).__name__, s.agent_id) for s in table.obstacles(now_sim=10.0)] == \
        [("TrafficState", 2), ("TrafficState", 5)]  # fmt: skip
    table.forget_cell(cell)  # the reader stops hearing that cell: its traffic is out of reach
    assert table.traffic(now_sim=10.0) == []


# ------------------------------------------------------------------------------------------------ real SITL + zenoh
def _cells_reader(z: zenoh.Session, x: np.ndarray, own_id: int = 99) -> tuple[NeighbourTable, ExitStack]:
    table = NeighbourTable(own_id=own_id)
    stack = ExitStack()
    stack.enter_context(table.attached(z, FLEET, near=x, rho=RHO))
    return table, stack


@pytest.mark.timeout(240)
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_bridge_publishes_a_vehicle_whose_agent_is_gone(autopilot: str) -> None:
    """Vehicle 1 has no agent on the bus: on the ground and disarmed it is no traffic; armed and taking off the
    bridge publishes it (from its GCS link, at the traffic rate) in its cell; vehicle 0's agent holds its token:
    never published. Agent 1 appearing ends vehicle 1's traffic; agent 1
    vanishing (its token withdrawn) brings it back. Garbage on a traffic key changes nothing."""
    ep = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    with SitlFleet(vehicles=2, speed=1.0, autopilot=autopilot) as fleet, ExitStack() as st:
        st.enter_context(zenoh.open(session.router_config(ep)))
        zb = st.enter_context(zenoh.open(session.client_config(ep)))
        za = st.enter_context(zenoh.open(session.client_config(ep)))
        truth = fleet.truth()
        x0, x1 = truth[0], truth[1]
        agent0 = st.enter_context(CellPublisher(za, FLEET, 0, RHO))
        agent0.put(codec.encode_agent(codec.AgentState(0, 0.0, x0, np.zeros(3))), x0)
        table, reading = _cells_reader(za, x1)
        st.enter_context(reading)
        links = st.enter_context(GcsLinks([fleet.ports.gcs_port], DEFAULT_HOME))
        bridge = TrafficBridge(zb, FLEET, 2, links, RHO)
        st.enter_context(BridgeThread(bridge))
        _wait(lambda: len(links.vehicles) == 2, 60.0, lambda: links.vehicles)  # their heartbeats (ArduPilot: nothing
        # else until asked)
        time.sleep(1.0)  # past the token grace: vehicle 1 is judged, on the ground and disarmed
        assert bridge.stats.published == {} and table.traffic() == []
        # a pilot (a GCS, a script) arms vehicle 1 and takes off: it flies without an agent on the bus
        link = st.enter_context(VehicleLink(f"udpin:127.0.0.1:{fleet.config.address(1).api_port}"))
        link.wait_vehicle(60.0, need_position=False)
        request_streams(link, 1, 10.0)  # ArduPilot streams nothing until asked
        link.wait_vehicle(60.0)
        _arm(link)
        control.takeoff(link, 3.0)  # flying (PX4 disarms a vehicle left armed on the ground)
        control.takeoff(link, 3.0)
        stamps: list[float] = []

        def heard_traffic() -> bool:
            got = table.traffic()
            if got and (not stamps or got[0].t > stamps[-1]):
                stamps.append(got[0].t)
            return len(stamps) >= 15

        _wait(heard_traffic, 120.0, lambda: (bridge.stats.as_dict(), len(links.vehicles), stamps))
        (s,) = table.traffic()
        assert s.agent_id == 1 and s.sysid == fleet.config.address(1).sysid and s.flags & codec.TRAFFIC_ARMED
        assert np.linalg.norm(s.x - fleet.truth()[1]) < 1.0, (s.x, fleet.truth()[1])  # its estimate, climbing
        assert s.autopilot == (12 if autopilot == "px4" else 3)
        # stamped on the team clock (UTC from SYSTEM_TIME) as the agents stamp, never on the vehicle's boot clock
        assert abs(s.t - ((fleet.config.utc_start or 0.0) + fleet.sim_time())) < 2.0, (s.t, fleet.sim_time())
        # the rate asked of a vehicle without its agent: ~10 Hz of its own clock (the GCS link's default is <= 5)
        assert float(np.median(np.diff(stamps[-10:]))) == pytest.approx(0.1, abs=0.03), stamps
        assert 0 not in bridge.stats.published  # vehicle 0's agent is on the bus
        # garbage on traffic keys (a wrong id, bytes, an agent's payload) is counted and dropped
        garbage = zb.declare_publisher(keys.traffic_state(FLEET, keys.cell_of(x1, RHO), 1))
        for bad in (b"", b"FZ\x01\x03" + bytes(82), codec.encode_traffic(_traffic(agent_id=6)),
                    codec.encode_agent(codec.AgentState(1, 1.0, x1, np.zeros(3)))):  # fmt: skip
            garbage.put(bad)
        _wait(lambda: table.rejected >= 3, 20.0, lambda: table.rejected)
        garbage.undeclare()
        assert [t.agent_id for t in table.traffic()] == [1]
        # agent 1 comes on the bus: the bridge stops publishing its vehicle
        agent1 = CellPublisher(za, FLEET, 1, RHO)
        agent1.put(codec.encode_agent(codec.AgentState(1, 0.0, x1, np.zeros(3))), x1)

        def stopped() -> bool:
            before = bridge.stats.published[1]
            time.sleep(0.5)
            return bridge.stats.published[1] == before

        _wait(stopped, 30.0, lambda: bridge.stats.as_dict())
        # and again when its token goes (SIGKILL, crash, exit: the same DELETE)
        before = bridge.stats.published[1]
        agent1.close()
        _wait(lambda: bridge.stats.published[1] > before + 5, 30.0, lambda: bridge.stats.as_dict())
        assert bridge.stats.published.get(0, 0) == 0


def _arm(link: VehicleLink) -> None:
    end = time.monotonic() + PATIENCE * 60.0
    while True:  # PX4 refuses to arm for a few seconds after boot
        try:
            control.arm_for_takeoff(link)
            return
        except control.CommandFailed:
            assert time.monotonic() < end, "the vehicle never armed"
            link.poll(0.5)


@pytest.mark.timeout(240)
def test_traffic_command_starts_bridges_and_stops_on_sigterm(tmp_path: Path) -> None:
    """``flycam-sitl traffic`` on a GCS port: publishes a vehicle without agent; SIGTERM ends it with exit 0; bad
    arguments are one error line and exit 2."""
    argv = [sys.executable, "-m", "flycam_sitl", "traffic", "--mission", "mission/fc6_straight.toml"]
    bad = subprocess.run([*argv, "--gcs", "udpin:127.0.0.1:0x"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "expected udpin:HOST:PORT" in bad.stderr
    ep = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "zenoh.json5", ep)
    mission = ROOT / "mission" / "fc6_straight.toml"
    with SitlFleet(vehicles=1) as fleet, ExitStack() as st:
        st.enter_context(zenoh.open(session.router_config(ep)))
        z = st.enter_context(zenoh.open(session.client_config(ep)))
        link = st.enter_context(VehicleLink(f"udpin:127.0.0.1:{fleet.config.address(0).api_port}"))
        link.wait_vehicle(60.0)
        _arm(link)
        control.takeoff(link, 3.0)  # flying (PX4 disarms a vehicle left armed on the ground)
        got: list[bytes] = []
        sub = z.declare_subscriber(keys.traffic_state_all("fc6_straight"), lambda s: got.append(s.payload.to_bytes()))
        log = open(tmp_path / "traffic.log", "wb")  # noqa: SIM115 - closed below
        proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "traffic", "--mission", str(mission),
                                 "--zenoh", str(zfile), "--gcs", f"udpin:127.0.0.1:{fleet.ports.gcs_port}"],
                                cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)  # fmt: skip
        try:
            _wait(lambda: len(got) >= 5 or proc.poll() is not None, 90.0,
                  lambda: (tmp_path / "traffic.log").read_text()[-2000:])  # fmt: skip
            assert proc.poll() is None
            assert codec.decode_traffic(got[-1]).agent_id == 0
            proc.terminate()
            assert proc.wait(timeout=30) == 0, (tmp_path / "traffic.log").read_text()[-2000:]
        finally:
            if proc.poll() is None:
                proc.kill()
            log.close()
            sub.undeclare()
        assert "publishing it as traffic" in (tmp_path / "traffic.log").read_text()
