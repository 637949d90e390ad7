"""MAV_CMD_INJECT_FAILURE over real UDP, as PX4 answers it: DENIED while SYS_FAILURE_EN is 0; GPS off (no fix,
health bit cleared, the estimate drifts, Land after the position is lost), GPS stuck, a motor off (the quad falls
and the crash is reported), the MAVLink signal off (silent until OK), the battery's monitoring off and back."""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS

NAN = math.nan
HOLD, LAND = 0x3040000, 0x6040000
GPS, MOTOR, MAVLINK_SIGNAL, BATTERY = 4, 101, 105, 100
OK, OFF, STUCK, GARBAGE = 0, 1, 2, 3


def _enable(gcs: MockGCS, fleet, value: int = 1) -> None:  # type: ignore[no-untyped-def]
    wire = struct.unpack("<f", struct.pack("<i", value))[0]  # PX4 encodes integers bytewise
    msg = mavlink.MAVLink_param_set_message(1, 1, b"SYS_FAILURE_EN", wire, mavlink.MAV_PARAM_TYPE_INT32)
    gcs.wait(lambda: gcs.send(1, msg) or fleet.vehicles[0].params["SYS_FAILURE_EN"] == value, 5, "SYS_FAILURE_EN")


def _takeoff(gcs: MockGCS, alt: float) -> None:
    assert gcs.arm(1) == 0
    assert gcs.command(1, 22, NAN, 0, 0, NAN, NAN, NAN, 488.0 + alt) == 0
    gcs.wait(lambda: abs(gcs.local(1)[2] + alt) < 0.3 and gcs.mode(1) == HOLD, 20, "takeoff")


def test_denied_until_enabled_then_gps_off_and_back(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    assert fleet.vehicles[0].params["SYS_FAILURE_EN"] == 0
    assert gcs.command(1, 420, GPS, OFF, 0) == 2  # DENIED, as PX4's mavlink receiver
    _enable(gcs, fleet)
    assert gcs.command(1, 420, BATTERY, OFF, 0) == 0  # the battery model's monitoring disconnects (battery.py)
    gcs.wait(lambda: gcs.get(1, "SYS_STATUS").voltage_battery == 65535, 5, "battery voltage unknown")
    assert gcs.get(1, "SYS_STATUS").battery_remaining == -1
    assert gcs.command(1, 420, BATTERY, STUCK, 0) == 3  # UNSUPPORTED for the battery
    assert gcs.command(1, 420, BATTERY, OK, 0) == 0  # reconnects
    gcs.wait(lambda: 0 < gcs.get(1, "SYS_STATUS").voltage_battery < 65535, 5, "battery voltage back")
    assert gcs.command(1, 420, GPS, GARBAGE, 0) == 3
    assert gcs.command(1, 420, 42, OFF, 0) == 3  # unknown unit
    assert gcs.command(1, 420, GPS, 1.5, 0) == 2 and gcs.command(1, 420, GPS, OFF, -1) == 2  # malformed
    _takeoff(gcs, 5.0)
    assert gcs.command(1, 420, GPS, OFF, 0) == 0
    gcs.wait(lambda: gcs.get(1, "GPS_RAW_INT").fix_type == 1, 5, "no fix (GPS_FIX_TYPE_NO_FIX)")
    assert gcs.get(1, "GPS_RAW_INT").satellites_visible == 0
    gcs.wait(lambda: not gcs.get(1, "SYS_STATUS").onboard_control_sensors_health & 32, 5, "GPS unhealthy")
    truth = fleet.snapshot()[1].x[0]
    reported = gcs.local(1)
    gcs.wait(lambda: math.dist(gcs.local(1)[:2], fleet.snapshot()[1].x[0, :2].tolist()) > 0.5, 10, "drift")
    # PX4 loses its position estimate (EKF2_NOAID_TOUT) and lands
    gcs.wait(lambda: gcs.mode(1) == LAND, 15, "Land after the position is lost")
    assert any("no global position" in t for t in gcs.statustext[1])
    assert math.dist(truth[:2], reported[:2]) < 0.5
    assert gcs.command(1, 420, GPS, OK, 0) == 0
    gcs.wait(lambda: gcs.get(1, "GPS_RAW_INT").fix_type == 3, 5, "fix back")
    gcs.wait(lambda: gcs.get(1, "SYS_STATUS").onboard_control_sensors_health & 32, 5, "GPS healthy")


def test_gps_stuck_freezes_the_reported_position(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    _enable(gcs, fleet)
    _takeoff(gcs, 3.0)
    assert gcs.command(1, 420, GPS, STUCK, 0) == 0
    frozen = gcs.local(1)
    assert gcs.command(1, 22, NAN, 0, 0, NAN, NAN, NAN, 488.0 + 8.0) == 0  # climb: the report stays put
    gcs.wait(lambda: fleet.snapshot()[1].x[0, 2] < -6.0, 15, "climbed")
    assert abs(gcs.local(1)[2] - frozen[2]) < 0.3 and gcs.get(1, "GPS_RAW_INT").fix_type == 3


def test_motor_off_falls_and_crashes(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    _enable(gcs, fleet)
    _takeoff(gcs, 6.0)
    assert gcs.command(1, 420, MOTOR, OFF, 9) == 2  # no motor 9 on a quad
    assert gcs.command(1, 420, MOTOR, OFF, 1) == 0
    v = fleet.vehicles[0]
    gcs.wait(lambda: any(t.startswith("Crash:") for t in gcs.statustext[1]), 15, "crash reported")
    gcs.wait(lambda: gcs.get(1, "HEARTBEAT").system_status == 6, 5, "EMERGENCY")
    assert v.crashed and v.crashes == 1
    assert fleet.arrays.motor_health[0].tolist() == [0.0, 1.0, 1.0, 1.0]
    assert gcs.command(1, 246, 1) == 0  # a reboot clears the failure
    gcs.wait(lambda: not v.offline and not v.crashed, 10, "rebooted")
    assert fleet.arrays.motor_health[0].tolist() == [1.0] * 4


def test_mavlink_signal_off_silences_the_vehicle(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    _enable(gcs, fleet)
    assert gcs.command(1, 420, MAVLINK_SIGNAL, OFF, 0) == 0  # the ACK still gets out
    n = gcs.count(1, "HEARTBEAT")
    gcs.wait(lambda: fleet.t > 3.0 + fleet.vehicles[0].failure.state.history[-1][0], 5, "3 s of sim time")
    assert gcs.count(1, "HEARTBEAT") <= n + 1
    assert gcs.command(1, 420, MAVLINK_SIGNAL, OK, 0) == 0
    gcs.wait(lambda: gcs.count(1, "HEARTBEAT") > n + 2, 5, "talking again")
