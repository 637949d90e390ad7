"""`flycam-sitl sitl --processes K` (issue 12 §2): the fleet split over K worker processes looks like one fleet.

Unit tests check the split and that a part of a fleet (FleetConfig ``first_vehicle``) has its vehicles' addresses,
spawn points and random streams of the whole fleet; the slow test flies 12 vehicles over 3 processes through real
pymavlink peers (one per vehicle's API port, a ground station on the GCS port) and reads the one truth block."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest
from proc_helpers import PATIENCE, cli_in_process
from pymavlink import mavutil

from flycam_sitl.adapters.config.world import NoisePreset, WorldSpec
from flycam_sitl.adapters.mavlink.link_faults import LinkFaultSpec
from flycam_sitl.apps.sitl import multi
from flycam_sitl.apps.sitl.config import FleetConfig
from flycam_sitl.apps.sitl.status import Col, StatusReader
from flycam_sitl.apps.sitl.world import World
from flycam_sitl.testing import GroundStation, SitlFleet, fleet_ports

N, K, MOVER = 12, 3, 7


def test_split_and_default() -> None:
    assert multi.split(12, 3) == ((0, 4), (4, 4), (8, 4))
    assert multi.split(10, 3) == ((0, 4), (4, 3), (7, 3))
    assert multi.default_processes(49, available=8) == 1
    assert multi.default_processes(50, available=8) == 2
    assert multi.default_processes(300, available=2) == 2
    assert multi.default_processes(1000, available=64) == 40


def test_part_has_the_whole_fleets_addresses_spawn_and_streams() -> None:
    spec = WorldSpec(gust_sigma=1.5, noise=NoisePreset.SIH, link=LinkFaultSpec(loss_pct=10.0))
    whole = FleetConfig(vehicles=N, seed=7, world=spec)
    parts = [multi.part_config(whole, f, n) for f, n in multi.split(N, K)]
    assert [p.validate() for p in parts] == [[], [], []]
    assert [p.address(i) for p in parts for i in range(p.vehicles)] == [whole.address(i) for i in range(N)]
    np.testing.assert_array_equal(np.concatenate([p.spawn_points() for p in parts]), whole.spawn_points())
    w = World(spec, N, 7)
    ws = [World(spec, p.vehicles, 7, p.first_vehicle, p.total) for p in parts]
    for _ in range(20):
        wind = w.step(0.01)
        np.testing.assert_array_equal(np.concatenate([x.step(0.01) for x in ws]), wind)  # type: ignore[misc]
    np.testing.assert_array_equal(np.concatenate([x.noise.pos for x in ws]), w.noise.pos)
    a, b = w.link_faults(MOVER, 1), ws[1].link_faults(MOVER - 4, 1)
    assert a is not None and b is not None
    assert [a.outgoing.rng.random() for _ in range(5)] == [b.outgoing.rng.random() for _ in range(5)]


def test_part_outside_its_fleet_is_refused() -> None:
    bad = FleetConfig(vehicles=4, first_vehicle=10, fleet_size=12)
    assert any(p.startswith("first_vehicle") for p in bad.validate())


@pytest.mark.parametrize("value", ["0", "13", "two"])
def test_bad_processes_is_a_one_line_error(value: str) -> None:
    r = cli_in_process("sitl", "--vehicles", str(N), "--processes", value)
    errors = [line for line in r.stderr.splitlines() if "error:" in line]
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert len(errors) == 1 and "--processes" in errors[0] and value in errors[0], r.stderr


def _heartbeat_sysids(fleet: SitlFleet) -> dict[int, int]:
    """Vehicle i -> the sysid of the first HEARTBEAT heard on vehicle i's own API port."""
    conns = {i: mavutil.mavlink_connection(f"udpin:127.0.0.1:{fleet.api_port(i)}", source_system=200 + i)
             for i in range(N)}  # fmt: skip
    got: dict[int, int] = {}
    try:
        deadline = time.monotonic() + PATIENCE * 60.0
        while len(got) < N and time.monotonic() < deadline:
            for i, c in conns.items():
                m = c.recv_match(type="HEARTBEAT", blocking=False)
                if m is not None and i not in got:
                    got[i] = m.get_srcSystem()
            time.sleep(0.01)
    finally:
        for c in conns.values():
            c.close()
    return got


@pytest.mark.slow
def test_twelve_vehicles_over_three_processes() -> None:
    fleet = SitlFleet(N, speed=4.0, processes=K)
    with fleet, GroundStation(fleet.gcs_port) as gcs:
        assert any(line.startswith("fleet ready") and f"{K} processes" in line for line in fleet.lines)
        parent = psutil.Process(fleet._proc.proc.pid)
        workers = [p for p in parent.children() if "flycam_sitl.apps.sitl.worker" in " ".join(p.cmdline())]
        assert len(workers) == K
        assert _heartbeat_sysids(fleet) == {i: fleet.sysid(i) for i in range(N)}
        for i in range(N):
            gcs.wait_heartbeat(fleet.sysid(i), timeout=60.0)
        ground = fleet.snapshot()
        assert ground.position.shape == (N, 3)
        np.testing.assert_allclose(ground.spawn[:, 1], np.arange(N) * 3.0, atol=0.11)  # the one-process row
        while fleet.sim_time() < 7.0:  # past PX4's preflight window (arming refused before)
            time.sleep(0.1)
        ground = fleet.snapshot()
        # a command to vehicle MOVER moves only it
        gcs.arm(fleet.sysid(MOVER))
        gcs.takeoff(fleet.sysid(MOVER), 4.0)
        gcs.wait_altitude(fleet.sysid(MOVER), 4.0, timeout=120.0)
        up = fleet.snapshot()
        climb = ground.position[:, 2] - up.position[:, 2]
        assert up.t > ground.t and climb[MOVER] > 3.0
        assert np.all(np.abs(np.delete(up.position - ground.position, MOVER, axis=0)) < 0.01)
        # then every other vehicle: all 12 rows of the truth move
        for i in range(N):
            if i != MOVER:
                gcs.arm(fleet.sysid(i))
                gcs.takeoff(fleet.sysid(i), 2.0)
        for i in range(N):
            gcs.wait_altitude(fleet.sysid(i), 4.0 if i == MOVER else 2.0, timeout=120.0)
        assert np.all(ground.position[:, 2] - fleet.snapshot().position[:, 2] > 1.5)
        status = StatusReader(fleet.config.truth_shm)  # the live view's block: all 12 rows, from 3 writers
        try:
            got = status.read()
            assert got is not None and got.rows.shape == (N, len(Col)) and np.all(got.rows[:, Col.ARMED] == 1.0)
        finally:
            status.close()
        rc = fleet.stop()  # SIGTERM to the parent: forwarded to every worker; 0 = every worker exited 0
        _gone, alive = psutil.wait_procs(workers, timeout=15.0)
        assert rc == 0 and not alive


@pytest.mark.slow
def test_a_worker_that_cannot_bind_fails_the_start(monkeypatch: pytest.MonkeyPatch) -> None:
    """A worker that cannot bind its ports fails the start-up: the parent reports it and exits 1."""
    import flycam_sitl.testing.fleet as kit_fleet

    monkeypatch.setattr(kit_fleet, "PORT_ATTEMPTS", 1)  # the kit would start again on new ports: here the taken one
    fleet = SitlFleet(4, processes=2)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # on vehicle 3's API socket (worker 1's)
    blocker.bind(("127.0.0.1", fleet.api_local_port(3)))
    try:
        with pytest.raises(RuntimeError, match="worker 1 .vehicles 2..3. exited with 1"):
            fleet.start()
    finally:
        blocker.close()
        fleet.stop()


def test_processes_one_is_one_process() -> None:
    """--processes 1 runs the fleet in the CLI's own process (no worker), as before --processes existed."""
    ports = fleet_ports(2)
    p = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "sitl", "--vehicles", "2", "--processes", "1",
                          "--base-port", str(ports.base_port), "--api-local-base", str(ports.api_local_base),
                          "--gcs-local-base", str(ports.gcs_local_base), "--gcs-port", str(ports.gcs_port)],
                         stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert p.stdout is not None
        lines = []
        for line in p.stdout:
            lines.append(line)
            if line.startswith("fleet ready"):
                break
        assert lines[-1].startswith("fleet ready") and "processes" not in lines[-1], lines
        assert psutil.Process(p.pid).children() == []
    finally:
        p.send_signal(signal.SIGTERM)
        assert p.wait(30) == 0


def test_pacer_waits_for_the_slowest_worker_and_not_for_a_dead_one() -> None:
    from flycam_sitl.apps.sitl.shm_parts import PART_WORDS, Pacer, T, trailer_words, write_trailer

    parts = ((0, 4), (4, 4))
    buf = np.zeros(10 + trailer_words(parts))
    write_trailer(buf, 10, parts)
    polls: list[float] = []
    pacer = Pacer(buf, 10, 0, polls.append, slack=0.02, stalled=0.2)
    buf[10 + 1 + PART_WORDS + T] = 1.0  # worker 1 at sim t = 1 s
    pacer(1.01, None)  # within the slack: no wait
    assert polls == []
    pacer(1.5, None)  # 0.5 s ahead of a worker whose clock does not move: waits, serving its sockets, then gives up
    assert len(polls) > 0 and pacer.waited > 0.0
    pacer.release()
