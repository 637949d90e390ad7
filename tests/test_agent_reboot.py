"""The agent rides out its vehicle rebooting (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) and its SITL process restarting on
the same ports (issue 11, section 1): it notices the boot time going back, logs it once, re-runs its start-up (arm,
take off, OFFBOARD) and flies back to its formation slot. With the kit's fixtures, as a user's test would."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.mavlink.client.flavour import ModeKind
from flycam_sitl.adapters.zenoh_bus.neighbours import TargetWatch
from flycam_sitl.core.formation import goal_kinematics
from flycam_sitl.core.target import target_state
from flycam_sitl.testing.waiting import wait_until

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "mission" / "fc6_straight.toml"
SLOT_M = 0.2  # "in its slot": within this of its formation goal (one camera alone: no neighbours to wait for)
pytestmark = pytest.mark.slow


def _slot_error(fleet: Any, watch: TargetWatch) -> float | None:
    """Distance (m) of vehicle 0 from camera 0's formation goal, from ground truth and the target's t0."""
    tgt = watch.latest()
    if tgt is None or not tgt.started:
        return None
    snap = fleet.snapshot()
    mission = load_mission(MISSION)
    g = goal_kinematics(target_state(mission.target, [snap.utc - tgt.t0]), mission.formation.offsets())  # team clock
    return float(np.linalg.norm(snap.position[0] - g.g[0, 0]))


@pytest.mark.fullstack
@pytest.mark.timeout(400)
def test_agent_flies_back_to_its_slot_after_its_vehicle_reboots(sitl: Any, gcs: Any, zenoh_router: Any,
                                                                agent: Any, target: Any) -> None:  # fmt: skip
    fleet = sitl(vehicles=2, speed=2.0)
    station = gcs(fleet)
    sysid = fleet.sysid(0)
    cam = agent(fleet, 0, MISSION, fleet_name="rb", extra_args=["--takeoff-alt", "3"])
    # the target follows vehicle 1's clock, which does not reboot
    target(fleet, MISSION, wait_agents=1, fleet_name="rb",
           extra_args=["--clock", f"mavlink:udpout:127.0.0.1:{fleet.gcs_local_port(1)}"])  # fmt: skip
    with zenoh_router.session() as z:
        watch = TargetWatch(stale_after_s=2.0)
        with watch.attached(z, "rb"):
            def in_slot() -> float | None:
                e = _slot_error(fleet, watch)
                return e if e is not None and e < SLOT_M else None

            wait_until(in_slot, 150, "camera 0 in its slot", lambda: f"{_slot_error(fleet, watch)} m; {cam.tail()}")
            # PX4 refuses a reboot while armed: the pilot kills the motors (force disarm), then reboots it
            assert station.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0) == 0
            station.wait_disarmed(sysid, 20)
            wait_until(lambda: fleet.snapshot().landed[0] or None, 30, "vehicle 0 on the ground", cam.tail)
            assert station.command(sysid, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0) == 0
            cam.wait_output("vehicle rebooted or its SITL restarted", 30)
            wait_until(lambda: station.armed(sysid) or None, 60, "re-armed by the agent", cam.tail)
            station.wait_mode(sysid, ModeKind.OFFBOARD, 90)
            wait_until(in_slot, 150, "camera 0 back in its slot", lambda: f"{_slot_error(fleet, watch)} m; "
                                                                          f"{cam.tail()}")  # fmt: skip
    assert cam.running(), cam.tail()
    log = cam.output()
    assert log.count("vehicle rebooted or its SITL restarted") == 1, log[-3000:]
    assert log.count("take-off complete") == 2 and "re-running the start-up" in log
    assert log.count("READY -> FORMATION") == 2


@pytest.mark.fullstack
@pytest.mark.timeout(400)
def test_after_its_sitl_is_killed_and_restarted_the_agent_rearms_or_with_on_reboot_hold_stays_down(
        sitl: Any, gcs: Any, zenoh_router: Any, agent: Any, tmp_path: Path) -> None:  # fmt: skip
    """One SITL of two vehicles killed in flight and restarted on the same ports (every vehicle on the ground, boot
    time 0): camera 0's agent (the default on_reboot) re-arms and is READY again; camera 1's, flying a mission with
    ``on_reboot = "hold"``, stays on the ground. The two are on separate buses (fleet names): no neighbours."""
    text = MISSION.read_text().replace("[mission]\n", '[mission]\non_reboot = "hold"\n', 1)
    hold = tmp_path / "hold.toml"
    hold.write_text(text.replace('"../vehicles/', f'"{ROOT / "vehicles"}/'))
    fleet = sitl(vehicles=2, speed=2.0)
    station = gcs(fleet)
    rearm, stay = fleet.sysid(0), fleet.sysid(1)
    cam = agent(fleet, 0, MISSION, fleet_name="rs", extra_args=["--takeoff-alt", "3"])
    cam_hold = agent(fleet, 1, hold, fleet_name="rh", extra_args=["--takeoff-alt", "3"])
    # once both agents are READY (holding in OFFBOARD): SIGKILL the SITL process, start a new one on the same ports
    for sysid, c in ((rearm, cam), (stay, cam_hold)):
        station.wait_mode(sysid, ModeKind.OFFBOARD, 120)
        c.wait_output("OFFBOARD -> READY", 30)
    os.kill(fleet._proc.proc.pid, signal.SIGKILL)  # the SITL dies in flight ...
    fleet.stop()
    time.sleep(1.0)
    fleet.start()  # ... and a new one comes up on the same ports
    for c in (cam, cam_hold):
        c.wait_output("vehicle rebooted or its SITL restarted", 60)
    cam_hold.wait_output("staying on the ground (mission on_reboot = hold)", 5)
    # camera 0: armed again, up, in OFFBOARD and READY again
    wait_until(lambda: station.armed(rearm) or None, 60, "re-armed by the agent", cam.tail)
    station.wait_altitude(rearm, 3.0, timeout=60, tolerance=0.5)
    station.wait_mode(rearm, ModeKind.OFFBOARD, 60)
    cam.wait_output("vehicle link lost", 1)
    wait_until(lambda: cam.output().count("OFFBOARD -> READY") == 2 or None, 60, "READY again", cam.tail)
    assert cam.running()
    assert -fleet.truth()[0, 2] > 2.0
    # camera 1 (on_reboot = hold): by now past PX4's preflight window, when its agent would have armed
    assert fleet.sim_time() > 6.0
    assert cam_hold.running() and not station.armed(stay)
    assert fleet.snapshot().landed[1]
    assert cam_hold.output().count("take-off complete") == 1
