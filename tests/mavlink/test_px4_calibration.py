"""MAV_CMD_PREFLIGHT_CALIBRATION over real UDP, as PX4's commander answers it: ACCEPTED, then the "[cal]" STATUSTEXT
protocol MAVSDK's calibration plugin parses. Gyro and level complete; the accelerometer of a vehicle resting level
finds only its "down" side and fails with "timeout: no motion" after five repeats (PX4 calibrate_from_orientation);
all zeros cancel; armed or busy: TEMPORARILY_REJECTED; baro: UNSUPPORTED."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS

NAN = math.nan
CAL = mavlink.MAV_CMD_PREFLIGHT_CALIBRATION
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3


def _cal(gcs: MockGCS) -> list[str]:
    return [t for t in gcs.statustext[1] if t.startswith("[cal]")]


def _wait_text(gcs: MockGCS, text: str, timeout: float = 10.0) -> list[str]:
    return gcs.wait(lambda: text in _cal(gcs) and _cal(gcs), timeout, text)  # type: ignore[no-any-return]


def test_gyro_and_level_complete_busy_rejected_cancel(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    assert gcs.command(1, CAL, 1, 0, 0, 0, 0, NAN, NAN) == ACCEPTED  # as MAVSDK sends it
    assert gcs.command(1, CAL, 0, 0, 0, 0, 2, 0, 0) == TEMPORARILY_REJECTED  # one calibration at a time
    texts = _wait_text(gcs, "[cal] calibration done: gyro")
    assert texts[0] == "[cal] calibration started: 2 gyro"
    progress = [int(t[len("[cal] progress <"):-1]) for t in texts if t.startswith("[cal] progress")]
    assert progress == list(range(10, 101, 10))
    gcs.statustext[1].clear()
    assert gcs.command(1, CAL, 0, 0, 0, 0, 2, 0, 0) == ACCEPTED  # level horizon
    assert _wait_text(gcs, "[cal] calibration done: level")[0] == "[cal] calibration started: 2 level"
    assert gcs.command(1, CAL, 0, 0, 0, 0, 0, 0, 0) == DENIED  # nothing to cancel
    gcs.statustext[1].clear()
    assert gcs.command(1, CAL, 0, 0, 0, 0, 2, 0, 0) == ACCEPTED
    assert gcs.command(1, CAL, 0, 0, 0, 0, 0, NAN, NAN) == ACCEPTED  # all zeros: cancel
    _wait_text(gcs, "[cal] calibration cancelled")
    assert "[cal] calibration done: level" not in _cal(gcs)
    assert gcs.command(1, CAL, 0, 0, 1, 0, 0, 0, 0) == UNSUPPORTED  # ground pressure
    assert gcs.arm(1) == ACCEPTED
    assert gcs.command(1, CAL, 1, 0, 0, 0, 0, 0, 0) == TEMPORARILY_REJECTED  # armed
    assert fleet.vehicles[0].calibration.running is None


def test_accelerometer_on_a_level_vehicle_times_out(make_fleet) -> None:
    _fleet, gcs, _ = make_fleet(1, speed=8.0)
    gcs.wait_heartbeat(1)
    assert gcs.command(1, CAL, 0, 0, 0, 0, 1, 0, 0) == ACCEPTED
    texts = _wait_text(gcs, "[cal] calibration failed: timeout: no motion", 20.0)
    assert texts[0] == "[cal] calibration started: 2 accel"
    assert texts[1] == "[cal] pending: back front left right up down"
    assert texts.count("[cal] down orientation detected") == 2
    assert texts.count("[cal] down side done, rotate to a different side") == 2
    assert texts.count("[cal] down side already completed") == 5
    assert "[cal] pending: back front left right up" in texts
    assert texts[-1] == "[cal] calibration failed: timeout: no motion"
    assert gcs.command(1, CAL, 1, 0, 0, 0, 0, 0, 0) == ACCEPTED  # free again
