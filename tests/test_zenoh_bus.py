"""Real zenoh sessions over tcp/127.0.0.1: neighbour table, liveliness, garbage on the keys."""

from __future__ import annotations

import time

import numpy as np
import zenoh

from flycam_sitl.adapters.zenoh_bus import codec, keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch

FLEET = "t"
CELL = (0, 0, -1)  # the cell of x = (i, 0, -7) with cells of 8 m


def _state(i: int, t: float) -> bytes:
    return codec.encode_agent(codec.AgentState(agent_id=i, t=t, x=np.array([i, 0.0, -7.0]), v=np.zeros(3)))


def _wait(pred, timeout: float = 5.0) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_neighbours_liveliness_and_garbage() -> None:
    ep = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    with zenoh.open(session.router_config(ep)) as router, zenoh.open(session.client_config(ep)) as me:
        table = NeighbourTable(own_id=0, stale_after_s=0.5)
        with table.attached(me, FLEET):
            other = zenoh.open(session.client_config(ep))
            try:
                tok = other.liveliness().declare_token(keys.agent_alive(FLEET, CELL, 1))
                pub = other.declare_publisher(keys.agent_state(FLEET, CELL, 1))
                raw = other.declare_publisher(keys.agent_state(FLEET, CELL, 2))
                assert _wait(lambda: table._alive.get(1) is True)
                t = 1.0

                def feed() -> bool:
                    nonlocal t
                    t += 0.04
                    pub.put(_state(1, t))
                    return table.present_ids() == [1]

                assert _wait(feed)
                assert _wait(lambda: table.present()[0].t == t)
                before = table.present()
                n_rej = table.rejected
                # garbage, wrong-id, NaN and replayed payloads on agent keys change nothing
                for bad in (b"", b"hello", b"\xff" * codec.AGENT_SIZE, _state(5, 9.0), _state(1, 0.5)):
                    pub.put(bad)
                    raw.put(bad)
                nan = bytearray(_state(2, 3.0))
                nan[20:28] = b"\x00\x00\x00\x00\x00\x00\xf8\x7f"
                raw.put(bytes(nan))
                assert _wait(lambda: table.rejected >= n_rej + 11), (table.rejected - n_rej)
                after = table.present()
                assert [s.agent_id for s in after] == [1]
                np.testing.assert_array_equal(after[0].x, before[0].x)
                assert after[0].t == before[0].t
                assert 2 not in table._latest
                # a closed (or crashed) session's token goes: the table drops the agent through its liveliness, not
                # through the 0.5 s staleness (no wall-clock bound here: staleness is the fake-clock test below)
                tok.undeclare()
                other.close()
                assert _wait(lambda: table._alive.get(1) is False and table.present_ids() == [], timeout=10.0)
                assert table.last_states() == {}
            finally:
                if not other.is_closed():
                    other.close()
        del router


def test_stale_neighbour_drops_out_without_liveliness() -> None:
    clock = [0.0]
    table = NeighbourTable(own_id=3, stale_after_s=0.5, max_lag_s=1.0, clock=lambda: clock[0])
    assert table.offer(keys.agent_state(FLEET, CELL, 4), _state(4, 10.0))
    assert not table.offer(keys.agent_state(FLEET, CELL, 3), _state(3, 10.0))  # own echo ignored
    assert table.present_ids() == [4]
    assert table.present_ids(now_sim=11.5) == []  # lags our sim clock by more than max_lag_s
    clock[0] = 0.6
    assert table.present_ids() == []  # no fresh sample for 0.6 s of wall time


def test_target_watch() -> None:
    clock = [0.0]
    w = TargetWatch(stale_after_s=0.5, clock=lambda: clock[0])
    ts = codec.TargetState(t=1.0, x=np.zeros(3), v=np.array([1.0, 0, 0]), a=np.zeros(3),
                           q=np.array([1.0, 0, 0, 0]), omega=np.zeros(3), size=np.array([2.0, 1.0, 1.0]))
    assert not w.offer("k", b"junk")
    assert w.latest() is None
    assert w.offer("k", codec.encode_target(ts))
    latest = w.latest()
    assert latest is not None and latest.t == 1.0
    clock[0] = 1.0
    assert w.latest() is None


def test_target_watch_staleness_on_the_vehicle_clock() -> None:
    """An agent judges the target's freshness on its vehicle's clock (the target's): at a real-time factor of 0.15
    the 50 Hz target comes ~0.13 s of wall time apart and a starved process reads it seconds late; fly's FC-10
    on PX4 held position on 112 such false losses (0.0-0.1 s of sim time each) and missed the formation; FC-8 on
    ArduCopter (load 25) lost a starved target for 0.5-0.7 s of vehicle time, held, and missed by 6-32 mm."""
    wall = [0.0]
    w = TargetWatch(stale_after_s=0.5, clock=lambda: wall[0])
    size = np.array([4.0, 2.0, 1.5])
    ts = codec.TargetState(t=100.0, x=np.zeros(3), v=np.array([2.0, 0, 0]), a=np.zeros(3),
                           q=np.array([1.0, 0, 0, 0]), omega=np.zeros(3), size=size, t0=90.0)  # fmt: skip
    assert w.offer("k", codec.encode_target(ts))
    wall[0] = 3.0  # 3 s of wall time without a sample, 0.04 s of the vehicle's
    assert w.latest() is None  # a reader without a vehicle clock: stale
    got = w.latest(now_sim=100.04)
    assert got is not None and got.t == 100.0 and got.t0 == 90.0
    assert w.latest(now_sim=100.7) is not None  # a starved target missed 0.7 s of the vehicle's time: still counts
    assert w.latest(now_sim=101.0) is not None  # at the limit, max_lag_s = 1 s
    assert w.latest(now_sim=101.01) is None  # the vehicle flew on 1.01 s without a target sample: lost
    wall[0] = 0.1
    assert w.latest() is not None and w.latest(now_sim=101.5) is None  # fresh by wall, stale by the vehicle's clock
    w.on_liveliness(type("S", (), {"kind": None})())  # the target's liveliness withdrawn (not a PUT)
    assert w.latest(now_sim=100.04) is None


def test_config_file_defaults_and_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "z.json5"
    p.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7447"] } }  // comment\n')
    cfg = session.load_config_file(p)
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert cfg.get_json("transport/link/tx/lease") == "1000"
    t = tmp_path / "z.toml"
    t.write_text('mode = "peer"\n[scouting.multicast]\nenabled = true\ninterface = "lo"\n')
    cfg = session.load_config_file(t)
    assert cfg.get_json("scouting/multicast/enabled") == "true"  # explicit opt-in is honoured
    assert cfg.get_json("mode") == '"peer"'
    bad = tmp_path / "bad.toml"
    bad.write_text("mode = \n")
    for path, match in ((bad, "bad.toml: invalid TOML"), (tmp_path / "none.json5", "cannot read"),
                        (tmp_path / "x.ini", "must end in")):
        try:
            session.load_config_file(path)
        except session.ZenohConfigError as exc:
            assert match in str(exc)
        else:
            raise AssertionError(f"{path} accepted")
    d = session.build_config()
    assert d.get_json("scouting/multicast/enabled") == "false"
    assert "127.0.0.1" in d.get_json("listen/endpoints")
