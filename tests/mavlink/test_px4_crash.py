"""Crashes (a hard touchdown stops the motors, disarms, EMERGENCY) and the reboot that recovers, over real UDP."""

from __future__ import annotations

import math

from sitl_gcs import MockGCS

from flycam_sitl.apps.sitl.crash import CrashDetector
from flycam_sitl.core.state import VehicleState

NAN7 = [math.nan] * 7
HOLD = 0x3040000


def test_detector_flags_fast_or_tilted_touchdowns_only() -> None:
    import numpy as np

    st = VehicleState.on_ground(np.zeros((3, 3)))
    det = CrashDetector(3)
    det.was_landed[:] = False  # all three in the air
    st.data[:, 5] = (1.0, 3.0, 1.0)  # down m/s before the frame
    tilt = math.radians(70.0)
    st.data[2, 6:15] = (1, 0, 0, 0, math.cos(tilt), -math.sin(tilt), 0, math.sin(tilt), math.cos(tilt))
    det.before(st.data)
    st.data[:, 22] = 1.0  # all touched the ground in this frame
    hits = det.after(st.data)
    assert [h[0] for h in hits] == [1, 2]
    assert abs(hits[0][1] - 3.0) < 1e-12 and abs(hits[1][2] - 70.0) < 1e-6
    assert det.count.tolist() == [0, 1, 1]
    assert det.after(st.data) == []  # still landed: no new touchdown


def _fly_to(gcs: MockGCS, alt: float) -> None:
    assert gcs.arm(1) == 0
    assert gcs.command(1, 22, math.nan, 0, 0, math.nan, math.nan, math.nan, 488.0 + alt) == 0
    gcs.wait(lambda: abs(gcs.local(1)[2] + alt) < 0.2 and gcs.mode(1) == HOLD, 20, "takeoff")


def test_crash_then_reboot_recovers(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=3.0)
    gcs.wait_heartbeat(1)
    _fly_to(gcs, 4.0)
    v = fleet.vehicles[0]
    boot_before = gcs.get(1, "SYSTEM_TIME").time_boot_ms
    assert gcs.arm(1, arm=False, force=True) == 0  # motors off at 4 m: ~8.9 m/s at the ground
    gcs.wait(lambda: gcs.get(1, "HEARTBEAT").system_status == 6, 10, "EMERGENCY")
    assert v.crashed and v.crashes == 1 and fleet.crashes.count.tolist() == [1]
    assert any(t.startswith("Crash:") for t in gcs.statustext[1])
    assert gcs.arm(1) == 2 and gcs.arm(1, force=True) == 2  # stays down until a reboot
    assert gcs.command(1, 246, 0) == 3  # only param1 = 1 (autopilot reboot) is simulated
    n_hb = gcs.count(1, "HEARTBEAT")
    assert gcs.command(1, 246, 1) == 0
    gcs.wait(lambda: v.offline, 2, "rebooting")
    assert gcs.count(1, "HEARTBEAT") <= n_hb + 1  # silent while rebooting (one heartbeat may be in flight)
    gcs.wait(lambda: not v.offline and gcs.get(1, "HEARTBEAT").system_status != 6, 10, "back from the reboot")
    assert not v.crashed and v.boot_time > 0 and gcs.mode(1) == HOLD
    # at its spawn point (the local origin), in the next LOCAL_POSITION_NED (the GCS link sends it at 1 Hz)
    gcs.wait(lambda: math.dist(gcs.local(1), (0.0, 0.0, 0.0)) < 1e-6, 5, "at the spawn point after the reboot")
    gcs.wait_heartbeat(1)
    assert gcs.get(1, "SYSTEM_TIME").time_boot_ms < boot_before  # boot time restarted
    _fly_to(gcs, 3.0)  # it flies again, with its parameters kept
    assert v.crashes == 1


def test_gentle_landing_is_no_crash(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=3.0)
    gcs.wait_heartbeat(1)
    _fly_to(gcs, 3.0)
    assert gcs.command(1, 21, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
    gcs.wait(lambda: not gcs.armed(1), 30, "landed and disarmed")
    assert not fleet.vehicles[0].crashed and fleet.crashes.count.tolist() == [0]
