"""A fleet past 254 vehicles: two MAVLink networks (blocks of 250), a MAVSDK client flying vehicle 257 (block 1,
sysid 8) and one pymavlink ground station per block's GCS port seeing 250 and 10 distinct systems."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from proc_helpers import PATIENCE
from sitl_gcs import MockGCS

from flycam_sitl.adapters.mavlink.addressing import AddressPlan
from flycam_sitl.adapters.ports import free_address_plan
from flycam_sitl.apps.sitl import FleetConfig, FleetProcess
from flycam_sitl.apps.sitl.process import FleetStartError

HERE = Path(__file__).resolve().parent
N = 260
FLOWN = 257  # block 1, sysid 8; vehicle 7 of block 0 has sysid 8 too


def _systems(gcs: MockGCS) -> set[int]:
    with gcs._lock:
        return {sid for (sid, t) in gcs.counts if t == "HEARTBEAT"}


def _started_fleet(tmp_path: Path, attempts: int = 3) -> tuple[FleetProcess, AddressPlan, list[MockGCS]]:
    """A started 260-vehicle fleet process and a GCS per block. Its 1042 ports are searched free and bound seconds
    later: a fleet starting meanwhile elsewhere on the machine (a parallel test run, another user) can take one
    (exit 1, "cannot bind ...: Address already in use"); only that is retried, on a new search."""
    for attempt in range(attempts):
        plan = free_address_plan(N)
        cfg = FleetConfig(vehicles=N, speed=0.5, base_port=plan.base_port, api_local_base=plan.api_local_base,
                          gcs_port=plan.gcs_port, gcs_local_base=plan.gcs_local_base)  # fmt: skip
        gcs = [MockGCS(plan.gcs_port), MockGCS(plan.gcs_port + 1)]
        err = tmp_path / f"sitl{attempt}.err"
        with open(err, "w") as fh:
            proc = FleetProcess(cfg, ready_timeout=300, stderr=fh.fileno())
            try:
                return proc.start(), plan, gcs
            except FleetStartError:
                for g in gcs:
                    g.close()
                if "Address already in use" not in err.read_text() or attempt == attempts - 1:
                    raise
    raise AssertionError("unreachable")


@pytest.mark.fullstack
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_260_vehicles_two_networks_and_mavsdk_beyond_254(tmp_path: Path) -> None:
    proc, plan, gcs = _started_fleet(tmp_path)
    addr = proc.config.address(FLOWN)
    try:
        assert (addr.block, addr.sysid, addr.gcs_port) == (1, 8, plan.gcs_port + 1)
        assert proc.lines[0].startswith("address rule: vehicle i -> block b = i // 250")
        assert proc.lines[1].startswith("block 0: vehicles 0..249 sysid 1..250")
        assert proc.lines[2].startswith("block 1: vehicles 250..259 sysid 1..10")
        assert f"gcs -> 127.0.0.1:{plan.gcs_port + 1}" in proc.lines[2]
        client = subprocess.run([sys.executable, "client_native_takeoff.py", str(addr.api_port)], cwd=HERE,
                                capture_output=True, text=True, timeout=600)  # fmt: skip
        lines = [x for x in client.stdout.splitlines() if x.startswith("{")]
        assert client.returncode == 0 and lines, f"client failed: {client.stdout[-2000:]} {client.stderr[-2000:]}"
        r = json.loads(lines[-1])
        assert r["sysid"] == 8 and r["armed"] and r["down"] < -2.0 and r["in_air"]
        # each block's GCS port is its own network: 250 and 10 distinct systems
        gcs[0].wait(lambda: len(_systems(gcs[0])) == 250, 120, "250 systems on block 0's GCS port")
        gcs[1].wait(lambda: len(_systems(gcs[1])) == 10, 120, "10 systems on block 1's GCS port")
        assert _systems(gcs[0]) == set(range(1, 251)) and _systems(gcs[1]) == set(range(1, 11))
        # the vehicle that flew is sysid 8 of block 1, not sysid 8 of block 0
        gcs[1].wait(lambda: gcs[1].armed(8), 30, "block 1's sysid 8 armed")
        assert not gcs[0].armed(8)
        _t, rows, _spawn = proc.truth()
        assert rows[FLOWN, 2] < -2.0 and rows[7, 22] == 1.0 and rows[7, 2] > -0.1  # truth: 257 up, 7 on ground
    finally:
        proc.stop()
        for g in gcs:
            g.close()


def test_agent_link_flies_the_vehicle_with_its_own_source_sysid_250() -> None:
    """The agent speaks as (250, 191) (client/link.py SOURCE_SYSTEM); vehicle 249 of every block is (250, 1):
    a different MAVLink component on the vehicle's own API link, so both work (here: a fleet with sysid_base 250)."""
    from flycam_sitl.adapters.mavlink.client import control
    from flycam_sitl.adapters.mavlink.client.link import SOURCE_COMPONENT, SOURCE_SYSTEM, VehicleLink
    from flycam_sitl.apps.sitl import Fleet

    assert (SOURCE_SYSTEM, SOURCE_COMPONENT) == (250, 191)
    plan = free_address_plan(1, sysid_base=250)
    cfg = FleetConfig(vehicles=1, speed=2.0, **{k: getattr(plan, k) for k in (
        "sysid_base", "base_port", "api_local_base", "gcs_port", "gcs_local_base")})  # fmt: skip
    gcs = MockGCS(plan.gcs_port)
    try:
        with Fleet(cfg) as fleet, VehicleLink(f"udpin:127.0.0.1:{cfg.address(0).api_port}", sysid=250) as link:
            link.wait_vehicle(30.0)
            assert link.sysid == 250 and link.compid == 1
            deadline = time.monotonic() + PATIENCE * 10.0
            while True:  # PX4 refuses to arm (TEMPORARILY_REJECTED) during its preflight window after boot
                try:
                    control.arm(link)
                    break
                except control.CommandFailed:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)
            control.takeoff(link, 2.0)
            gcs.wait(lambda: gcs.local(250)[2] < -1.5, 30, "sysid 250 climbing (seen by the GCS)")
            assert fleet.vehicles[0].armed and fleet.vehicles[0].counts["ignored_target"] == 0
    finally:
        gcs.close()
