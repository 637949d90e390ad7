"""PX4's stick modes over real UDP: MANUAL_CONTROL in POSCTL (velocity) and ALTCTL (tilt, altitude held), the RC
loss failsafe (COM_RC_LOSS_T -> NAV_RCL_ACT) and garbage MANUAL_CONTROL."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS

from flycam_sitl.adapters.mavlink.manual import Sticks, decode_sticks, expo_deadzone

NAN = math.nan
HOLD, RTL, POSCTL, ALTCTL = 0x3040000, 0x5040000, 0x30000, 0x20000


def _sticks(sysid: int, x: int = 0, y: int = 0, z: int = 500, r: int = 0, target: int | None = None):  # type: ignore[no-untyped-def]
    return lambda: mavlink.MAVLink_manual_control_message(sysid if target is None else target, x, y, z, r, 0)


def _takeoff(gcs: MockGCS, alt: float = 5.0) -> None:
    assert gcs.arm(1) == 0
    assert gcs.command(1, 22, NAN, 0, 0, NAN, NAN, NAN, 488.0 + alt) == 0
    gcs.wait(lambda: abs(gcs.local(1)[2] + alt) < 0.3 and gcs.mode(1) == HOLD, 20, "takeoff")


def _patient_rc(gcs: MockGCS, fleet) -> None:  # type: ignore[no-untyped-def]
    """COM_RC_LOSS_T 3 s for a test that flies the sticks, not their loss: a test client starved for 0.5 s (a loaded
    machine) would otherwise lose RC, as a laggy radio does, and the failsafe would take the vehicle."""
    msg = mavlink.MAVLink_param_set_message(1, 1, b"COM_RC_LOSS_T", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)
    gcs.wait(lambda: gcs.send(1, msg) or fleet.vehicles[0].params["COM_RC_LOSS_T"] == 3.0, 5, "COM_RC_LOSS_T")


def _velocity(gcs: MockGCS) -> tuple[float, float, float]:
    m = gcs.get(1, "LOCAL_POSITION_NED")
    return (m.vx, m.vy, m.vz)


def test_sticks_decode_as_px4_reads_them() -> None:
    msg = mavlink.MAVLink_manual_control_message(1, 1000, -500, 500, 250, 0)
    assert decode_sticks(msg) == Sticks(1.0, -0.5, 0.0, 0.25)
    assert decode_sticks(mavlink.MAVLink_manual_control_message(1, 0, 0, 1000, 0, 0)).throttle == 1.0
    assert decode_sticks(mavlink.MAVLink_manual_control_message(1, 0, 0, 0, 0, 0)).throttle == -1.0
    assert decode_sticks(mavlink.MAVLink_manual_control_message(1, 0x7FFF, 0, 0x7FFF, 0, 0)) == Sticks()
    for bad in ((1001, 0, 500, 0), (0, -2000, 500, 0), (0, 0, 5000, 0), (0, 0, 500, -1001)):
        try:
            decode_sticks(mavlink.MAVLink_manual_control_message(1, *bad, 0))
        except ValueError as exc:
            assert "outside" in str(exc)
        else:
            raise AssertionError(f"{bad} accepted")
    assert expo_deadzone(0.05, 0.6, 0.1) == 0.0 and expo_deadzone(1.0, 0.6, 0.1) == 1.0
    assert abs(expo_deadzone(0.55, 0.0, 0.1) - 0.5) < 1e-12 and expo_deadzone(-1.0, 0.6, 0.1) == -1.0


@pytest.mark.slow
def test_posctl_needs_manual_control_then_sticks_fly_it(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    _patient_rc(gcs, fleet)
    _takeoff(gcs)
    assert gcs.set_mode(1, 3) == 0 and gcs.mode(1) == HOLD  # PX4: accepted, stays in Hold without RC
    gcs.stream(1, _sticks(1))
    gcs.wait(lambda: gcs.set_mode(1, 3) == 0 and gcs.mode(1) == POSCTL, 5, "POSCTL with sticks")
    gcs.stream(1, _sticks(1, x=1000))  # full forward: MPC_VEL_MANUAL (10 m/s) north (heading 0)
    gcs.wait(lambda: _velocity(gcs)[0] > 9.3, 15, "10 m/s forward")
    vx, vy, _ = _velocity(gcs)
    assert vx < 10.6 and abs(vy) < 0.5 and abs(gcs.local(1)[2] + 5.0) < 1.0
    gcs.stream(1, _sticks(1, y=-1000))  # full left: west
    gcs.wait(lambda: _velocity(gcs)[1] < -9.3 and abs(_velocity(gcs)[0]) < 0.5, 15, "10 m/s west")
    gcs.stream(1, _sticks(1))  # centred: brakes and locks the position
    gcs.wait(lambda: math.hypot(*_velocity(gcs)[:2]) < 0.1, 15, "stopped")
    here = gcs.local(1)
    gcs.stream(1, _sticks(1, z=1000))  # full throttle: MPC_Z_VEL_MAX_UP (3 m/s) up
    gcs.wait(lambda: _velocity(gcs)[2] < -2.8, 10, "3 m/s climb")
    assert math.dist(gcs.local(1)[:2], here[:2]) < 1.0  # position locked while climbing
    assert _velocity(gcs)[2] > -3.3


def test_altctl_tilts_with_the_sticks_and_holds_altitude(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    _patient_rc(gcs, fleet)
    _takeoff(gcs)
    gcs.stream(1, _sticks(1))
    gcs.wait(lambda: gcs.set_mode(1, 2) == 0 and gcs.mode(1) == ALTCTL, 5, "ALTCTL with sticks")
    gcs.stream(1, _sticks(1, x=1000))  # full forward: MPC_MAN_TILT_MAX (35 deg) nose down
    gcs.wait(lambda: gcs.get(1, "ATTITUDE").pitch < math.radians(-30), 10, "tilted forward")
    # g tan(35 deg) = 6.9 m/s^2 against the x500's drag (1/s): it levels off near 6.9 m/s
    gcs.wait(lambda: _velocity(gcs)[0] > 6.0, 10, "accelerating forward")
    assert gcs.get(1, "ATTITUDE").pitch > math.radians(-38)
    assert abs(gcs.local(1)[2] + 5.0) < 1.0  # altitude held
    gcs.stream(1, _sticks(1))  # centred: level, no velocity loop -> it drifts on, slowed by drag only
    gcs.wait(lambda: abs(gcs.get(1, "ATTITUDE").pitch) < math.radians(3), 10, "level")
    assert _velocity(gcs)[0] > 1.0 and abs(gcs.local(1)[2] + 5.0) < 1.0


def test_rc_loss_fires_nav_rcl_act_and_arming_rules(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    gcs.wait(lambda: fleet.vehicles[0].prearm_ok, 5, "preflight")
    gcs.stream(1, _sticks(1, z=1000))
    gcs.wait(lambda: gcs.set_mode(1, 3) == 0 and gcs.mode(1) == POSCTL, 5, "POSCTL on the ground")
    assert gcs.arm(1) == 2  # throttle above centre
    assert any("throttle above center" in t for t in gcs.statustext[1])
    gcs.stream(1, _sticks(1, z=500))
    gcs.wait(lambda: gcs.arm(1) == 0, 5, "armed in POSCTL")
    gcs.stream(1, _sticks(1, z=1000))  # takes off on the throttle
    gcs.wait(lambda: gcs.local(1)[2] < -4.0, 15, "climbed on the stick")
    gcs.stream(1, _sticks(1, z=500))
    gcs.stream(1, None)  # the sticks stop: COM_RC_LOSS_T 0.5 s -> NAV_RCL_ACT 2 (Return)
    gcs.wait(lambda: gcs.mode(1) == RTL, 10, "RTL on manual control loss")
    assert any("manual control lost, return" in t for t in gcs.statustext[1])
    assert gcs.get(1, "HEARTBEAT").system_status == 5  # failsafe: CRITICAL
    gcs.stream(1, _sticks(1))  # regained: Return stays (PX4 clears it on a mode change only)
    gcs.wait(lambda: any("regained" in t for t in gcs.statustext[1]), 5, "regained")
    assert gcs.mode(1) == RTL


def test_garbage_manual_control_is_ignored(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    v = fleet.vehicles[0]
    gcs.stream(1, _sticks(1, x=3000))  # out of range
    gcs.wait(lambda: v.counts.get("bad_manual", 0) >= 3, 5, "refused")
    gcs.stream(1, _sticks(1, target=7))  # another system
    gcs.wait(lambda: v.counts["ignored_target"] >= 3, 5, "dropped")
    gcs.send(1, mavlink.MAVLink_manual_control_message(0, 0, 0, 500, 0, 0))  # broadcast: PX4 wants its own id
    assert gcs.set_mode(1, 3) == 0 and gcs.mode(1) == HOLD  # no valid sticks: no RC, no POSCTL
    gcs.send_raw(1, b"\xfd\x0b\x00\x00\x00\x01\x01\x45\x00\x00" + bytes(13))  # bad CRC
    gcs.stream(1, None)
    gcs.wait_heartbeat(1)
    assert not v.personality.rc_available()


def _set_int(gcs: MockGCS, fleet, name: str, value: int) -> None:  # type: ignore[no-untyped-def]
    wire = struct.unpack("<f", struct.pack("<i", value))[0]  # PX4 encodes integers bytewise
    msg = mavlink.MAVLink_param_set_message(1, 1, name.encode(), wire, mavlink.MAV_PARAM_TYPE_INT32)
    gcs.wait(lambda: gcs.send(1, msg) or fleet.vehicles[0].params[name] == value, 5, name)


def test_hold_failsafe_returns_to_posctl_and_offboard_loss_with_rc_goes_to_posctl(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=5.0)
    gcs.wait_heartbeat(1)
    _set_int(gcs, fleet, "NAV_RCL_ACT", 1)  # Hold
    _takeoff(gcs)
    gcs.stream(1, _sticks(1))
    gcs.wait(lambda: gcs.set_mode(1, 3) == 0 and gcs.mode(1) == POSCTL, 5, "POSCTL")
    gcs.stream(1, None)
    gcs.wait(lambda: gcs.mode(1) == HOLD, 10, "Hold on manual control loss")
    assert any("manual control lost, hold" in t for t in gcs.statustext[1])
    gcs.stream(1, _sticks(1))  # regained: back to the stick mode, failsafe cleared
    gcs.wait(lambda: gcs.mode(1) == POSCTL and gcs.get(1, "HEARTBEAT").system_status == 4, 5, "back in POSCTL")
    # offboard loss while RC is present: COM_OBL_RC_ACT 0 (Position) -> POSCTL, not the no-RC Return
    gcs.stream(1, lambda: gcs.position_target(1, 0b110111111000, (0.0, 0.0, -5.0)))
    gcs.wait(lambda: gcs.offboard(1), 5, "OFFBOARD")
    gcs.stream(1, _sticks(1))  # the setpoints stop, the sticks go on
    gcs.wait(lambda: gcs.mode(1) == POSCTL, 10, "POSCTL on offboard loss with RC")
    assert any("no offboard signal, position" in t for t in gcs.statustext[1])
