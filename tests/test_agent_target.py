"""The target process publishes the mission's trajectory at >= 25 Hz; default zenoh configs find each other."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from proc_helpers import PATIENCE

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.zenoh_bus import codec, keys, session
from flycam_sitl.core.target import target_state

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_sinusoid.toml"


def test_target_process_rate_and_trajectory(tmp_path: Path) -> None:
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "z.json5", router)
    proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "target", "--mission", str(MISSION), "--zenoh",
                             str(zfile), "--fleet", "tgt", "--wait-agents", "0", "--speed", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    samples: list[codec.TargetState] = []
    lock = threading.Lock()

    def on_sample(s: zenoh.Sample) -> None:
        with lock:
            samples.append(codec.decode_target(s.payload.to_bytes()))

    try:
        with zenoh.open(session.router_config(router)) as z:
            sub = z.declare_subscriber(keys.target_state("tgt"), on_sample)
            end = time.monotonic() + PATIENCE * 30
            while time.monotonic() < end and len(samples) < 150:  # 3 s of its clock
                time.sleep(0.05)
            sub.undeclare()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
    assert proc.returncode == 0, proc.stderr.read().decode() if proc.stderr else ""
    mission = load_mission(MISSION)
    with lock:
        got = list(samples)
    assert len(got) >= 150
    for s in got:
        assert s.started and np.array_equal(s.size, np.array(mission.target.size))
        exp = target_state(mission.target, [s.t - s.t0])
        np.testing.assert_allclose(s.x, exp.x[0], atol=1e-9)
        np.testing.assert_allclose(s.v, exp.v[0], atol=1e-9)
        assert abs(s.omega[2] - exp.yaw_rate[0]) < 1e-9
    ts = np.array([s.t for s in got])
    assert np.all(np.diff(ts) > 0)
    rate_sim = (len(ts) - 1) / (ts[-1] - ts[0])
    assert 45 < rate_sim < 55  # 50 Hz of its clock


def test_default_peer_configs_meet_through_a_router() -> None:
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    got: list[bytes] = []
    with zenoh.open(session.router_config(router)):
        a_cfg = session.build_config(connect=[router])  # the embedded default, but this test's router
        b_cfg = session.build_config(connect=[router])
        with zenoh.open(a_cfg) as a, zenoh.open(b_cfg) as b:
            sub = b.declare_subscriber("flycam/x/agent/1/state", lambda s: got.append(s.payload.to_bytes()))
            pub = session.state_publisher(a, "flycam/x/agent/1/state")
            end = time.monotonic() + PATIENCE * 5
            while not got and time.monotonic() < end:
                pub.put(b"ping")
                time.sleep(0.05)
            sub.undeclare()
    assert got and got[0] == b"ping"


def _agent(i: int, flags: int) -> codec.AgentState:
    return codec.AgentState(agent_id=i, t=1.0, x=np.zeros(3), v=np.zeros(3), flags=flags)


def test_waiting_for_names_agents_and_their_last_phase() -> None:
    from flycam_sitl.apps.target import waiting_for

    last = {0: _agent(0, codec.with_phase(codec.FLAG_AIRBORNE, codec.AgentPhase.TAKEOFF)),
            1: _agent(1, codec.with_phase(codec.FLAG_READY | 3, codec.AgentPhase.READY)),
            3: _agent(3, codec.FLAG_AIRBORNE)}  # fmt: skip
    assert waiting_for(4, {1}, last) == "0 (TAKEOFF), 2 (not heard), 3 (flags 0x1)"
    assert waiting_for(2, {0, 1}, last) == "none"
    assert codec.decode_agent(codec.encode_agent(last[0])).phase is codec.AgentPhase.TAKEOFF
    assert codec.phase_of(0xF00) is codec.AgentPhase.UNKNOWN  # a phase number this build does not know


def test_target_log_names_the_agents_it_waits_for(tmp_path: Path) -> None:
    router = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    zfile = session.write_client_config(tmp_path / "z.json5", router)
    log = tmp_path / "target.log"
    with zenoh.open(session.router_config(router)) as z:
        pub = session.state_publisher(z, keys.agent_state("wt", (0, 0, -1), 1))
        token = z.liveliness().declare_token(keys.agent_alive("wt", (0, 0, -1), 1))
        with open(log, "wb") as f:
            proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "target", "--mission", str(MISSION),
                                     "--zenoh", str(zfile), "--fleet", "wt", "--wait-agents", "6"],
                                    stdout=f, stderr=subprocess.STDOUT)  # fmt: skip
        try:
            state = _agent(1, codec.with_phase(codec.FLAG_AIRBORNE, codec.AgentPhase.TAKEOFF))
            end = time.monotonic() + PATIENCE * 40
            while time.monotonic() < end and "not ready: 0 (not heard), 1 (TAKEOFF)" not in log.read_text():
                pub.put(codec.encode_agent(state))
                time.sleep(0.1)
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(10)
            pub.undeclare()
            token.undeclare()
    text = log.read_text()
    assert "waiting for 6 more READY agent(s) of 6" in text, text[-2000:]
    assert "not ready: 0 (not heard), 1 (TAKEOFF), 2 (not heard), 3 (not heard), 4 (not heard), 5 (not heard)" in text
