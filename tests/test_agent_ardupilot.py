"""The client's ArduPilot flavour without a SITL: mode kinds and requests, the take-off command (never NaN), the
take-off watch on ArduCopter's landed states, and a real UDP peer speaking ArduCopter (flavour detection, time
stamps without HIGHRES_IMU)."""

from __future__ import annotations

import math
import time

import pytest
from proc_helpers import PATIENCE
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.client.flavour import (
    ARDUPILOT,
    PX4,
    LandedState,
    ModeKind,
    NoModeTable,
    UnknownFlavour,
    flavour_for,
)
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.copter_modes import CopterMode
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.apps.agent.phases import TakeoffSignal, TakeoffWatch


def test_flavour_is_chosen_from_the_heartbeat_autopilot() -> None:
    assert flavour_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) is ARDUPILOT
    assert flavour_for(mavlink.MAV_AUTOPILOT_PX4) is PX4
    other = flavour_for(mavlink.MAV_AUTOPILOT_GENERIC)
    assert isinstance(other, UnknownFlavour) and other.kind(4) is ModeKind.OTHER


def test_ardupilot_mode_kinds_and_requests() -> None:
    kinds = {m: ARDUPILOT.kind(m.value) for m in CopterMode}
    assert kinds[CopterMode.GUIDED] is ModeKind.OFFBOARD
    assert kinds[CopterMode.LOITER] is ModeKind.HOLD and kinds[CopterMode.BRAKE] is ModeKind.HOLD
    assert kinds[CopterMode.LAND] is ModeKind.LAND and kinds[CopterMode.RTL] is ModeKind.RTL
    assert kinds[CopterMode.SMART_RTL] is ModeKind.RTL
    assert {k for m, k in kinds.items() if m not in (CopterMode.GUIDED, CopterMode.LOITER, CopterMode.BRAKE,
                                                      CopterMode.LAND, CopterMode.RTL, CopterMode.SMART_RTL)} == {
        ModeKind.OTHER}  # fmt: skip
    assert ARDUPILOT.kind(8) is ModeKind.OTHER and ARDUPILOT.kind(0x00060000) is ModeKind.OTHER  # no mode 8; PX4's
    assert ARDUPILOT.mode_name(4) == "GUIDED" and ARDUPILOT.mode_name(99) == "MODE99"
    # DO_SET_MODE param2 = Copter mode number, param3 = 0 (finite)
    assert ARDUPILOT.set_mode_params(ModeKind.OFFBOARD) == (4.0, 0.0)
    assert ARDUPILOT.set_mode_params(ModeKind.HOLD) == (17.0, 0.0)  # BRAKE: LOITER lands without RC sticks
    assert ARDUPILOT.set_mode_params(ModeKind.LAND) == (9.0, 0.0)
    assert ARDUPILOT.set_mode_params(ModeKind.RTL) == (6.0, 0.0)
    for kind in (ModeKind.TAKEOFF, ModeKind.READY, ModeKind.OTHER):  # ArduCopter has no such mode
        with pytest.raises(NoModeTable):
            ARDUPILOT.set_mode_params(kind)
    # the PX4 flavour is unchanged
    assert PX4.set_mode_params(ModeKind.OFFBOARD) == (6.0, 0.0) and PX4.arm_mode is None


def test_ardupilot_takeoff_is_guided_param7_and_no_parameter() -> None:
    assert ARDUPILOT.arm_mode is ModeKind.OFFBOARD  # GUIDED before arming
    assert ARDUPILOT.takeoff_params(7.3) == []  # no MIS_TAKEOFF_ALT (ArduCopter has no such parameter)
    cmd = ARDUPILOT.takeoff_command(7.3)
    assert len(cmd) == 7 and cmd[6] == 7.3 and all(math.isfinite(p) for p in cmd)
    for bad in (math.nan, math.inf, 0.0, -2.0):  # a NaN altitude crashes real ArduCopter SITL: never sent
        with pytest.raises(NoModeTable):
            ARDUPILOT.takeoff_command(bad)
    assert math.isnan(PX4.takeoff_command(7.3)[6]) and PX4.takeoff_params(7.3) == [("MIS_TAKEOFF_ALT", 7.3)]
    assert ARDUPILOT.quiet_until_asked and not PX4.quiet_until_asked
    assert ARDUPILOT.offboard_stream_s == 0.0 and PX4.offboard_stream_s == 1.3


def test_takeoff_watch_waits_for_arducopter_to_finish_its_takeoff() -> None:
    """ArduCopter stays in GUIDED: its landed state TAKEOFF (then IN_AIR) says when the take-off is done; the altitude
    fallback must not cut it short while the autopilot still says TAKEOFF."""
    w = TakeoffWatch(7.0)
    assert w.update(ModeKind.OFFBOARD, LandedState.ON_GROUND, 0.0) is TakeoffSignal.NONE
    for z in (1.0, 5.6, 6.9, 7.2):  # inside the 2.1 m tolerance from 4.9 m, but still taking off
        assert w.update(ModeKind.OFFBOARD, LandedState.TAKEOFF, z) is TakeoffSignal.NONE
    assert w.update(ModeKind.OFFBOARD, LandedState.IN_AIR, 7.1) is TakeoffSignal.LANDED_STATE
    # without EXTENDED_SYS_STATE (landed UNDEFINED) the altitude decides
    assert TakeoffWatch(7.0).update(ModeKind.OFFBOARD, LandedState.UNDEFINED, 5.0) is TakeoffSignal.ALTITUDE


def test_link_detects_arducopter_and_stamps_positions_without_highres_imu() -> None:
    """A real UDP peer speaking like ArduCopter (autopilot 3, GUIDED): the link picks the ArduPilot flavour, and a
    LOCAL_POSITION_NED without a same-instant HIGHRES_IMU is stamped at the middle of its millisecond; with one, at
    the microsecond."""
    port = free_udp_block(1)
    with VehicleLink(f"udpin:127.0.0.1:{port}") as link:
        peer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=7, source_component=1)
        try:
            def send_until(pred: object, send: object) -> None:
                end = time.monotonic() + PATIENCE * 5.0
                while time.monotonic() < end:
                    send()  # type: ignore[operator]
                    link.poll(0.05)
                    if pred():  # type: ignore[operator]
                        return
                raise AssertionError("the link never saw it")

            hb = lambda: peer.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR,  # noqa: E731
                                                  mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, 4, 4)
            send_until(lambda: link.sysid == 7, hb)
            assert link.tm.flavour is ARDUPILOT and link.tm.mode is ModeKind.OFFBOARD and link.tm.armed
            assert link.tm.mode_name == "GUIDED"
            send_until(lambda: link.tm.t_ms == 1234,
                       lambda: peer.mav.local_position_ned_send(1234, 1.0, 2.0, -7.0, 0.5, 0.0, 0.0))
            assert link.tm.t == pytest.approx(1.2345, abs=1e-9)
            assert link.tm.x.tolist() == [1.0, 2.0, -7.0]

            def imu_then_position() -> None:
                peer.mav.highres_imu_send(1_240_400, *([0.0] * 13), 0)
                peer.mav.local_position_ned_send(1240, 1.0, 2.0, -7.0, 0.5, 0.0, 0.0)

            send_until(lambda: link.tm.t_ms == 1240, imu_then_position)
            assert link.tm.t == pytest.approx(1.2404, abs=1e-9)
        finally:
            peer.close()
