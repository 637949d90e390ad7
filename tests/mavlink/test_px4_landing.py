"""PX4 after a landing, as the recorded SIH flights show it: the land detector's stages before ON_GROUND, the
auto-disarm COM_DISARM_LAND after that, and the mode a disarm returns to (the last one the user selected that allows
arming: OFFBOARD after an RTL flown from OFFBOARD, Hold after Takeoff -> Land)."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS

from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.apps.sitl.personality.px4.land_detector import landed_delay_s, low_thrust_s

HOLD, OFFBOARD, RTL, LAND = 0x03040000, 0x00060000, 0x05040000, 0x06040000
POSITION_MASK = 0x0DF8  # position + yaw, as the recorded script streams it


def _landed_states(gcs: MockGCS) -> list[int]:
    """EXTENDED_SYS_STATE landed_state changes kept so far."""
    out: list[int] = []
    for m in list(gcs.messages):
        if m.get_type() == "EXTENDED_SYS_STATE" and (not out or out[-1] != m.landed_state):
            out.append(int(m.landed_state))
    return out


def _take_off(gcs: MockGCS, fleet: Any) -> None:
    """Arm and NAV_TAKEOFF to MIS_TAKEOFF_ALT (2.5 m), until Takeoff has handed over to Hold."""
    v = fleet.vehicles[0]
    gcs.wait_heartbeat(1)
    gcs.wait(lambda: v.personality.preflight_ok(), 30, "preflight checks")
    assert gcs.arm(1) == 0
    assert gcs.command(1, mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == 0
    gcs.wait(lambda: -v.arrays.position(v.index)[2] > 2.0 and gcs.mode(1) == HOLD, 120,
             f"takeoff done (mode {gcs.mode(1):#x}, z {v.arrays.position(v.index)[2]:.2f})")  # fmt: skip


def _wait_disarmed(gcs: MockGCS, fleet: Any) -> float:
    """Until the HEARTBEAT says disarmed; the vehicle time of the disarm (armed once since its last arm)."""
    v = fleet.vehicles[0]
    gcs.wait(lambda: not gcs.armed(1), 180, f"disarm (landed_state {_landed_states(gcs)})")
    return float(v.armed_time + v.armed_total)


def test_rtl_from_offboard_lands_through_the_detector_stages_and_returns_to_offboard(make_fleet: Any) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.keep.add("EXTENDED_SYS_STATE")
    v = fleet.vehicles[0]
    params = v.params
    # PX4's figures: the thrust unwinds below the ground-contact threshold, then LNDMC_TRIG_TIME's three stages
    assert params["LNDMC_TRIG_TIME"] == 1.0 and params["COM_DISARM_LAND"] == 2.0
    delay = landed_delay_s(params)
    assert 0.5 < low_thrust_s(params) < 2.5 and delay == low_thrust_s(params) + 1.0
    # the recorded SIH landings: 2.2 / 2.3-3.3 s from the touchdown to ON_GROUND, disarmed 4.2 / 4.3-6.1 s after it
    assert 2.15 <= delay <= 3.3 and 4.15 <= delay + params["COM_DISARM_LAND"] <= 6.1

    _take_off(gcs, fleet)
    x0 = v.arrays.position(v.index)
    gcs.stream(1, lambda: gcs.position_target(1, POSITION_MASK, (x0[0] + 3.0, x0[1], x0[2])))
    gcs.wait(lambda: gcs.offboard(1), 30, "OFFBOARD")
    gcs.stream(1, None)
    assert gcs.command(1, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    gcs.wait_mode(1, RTL, 10)
    disarmed_at = _wait_disarmed(gcs, fleet)

    detector = v.personality.land_detector
    touchdown, landed = detector.contact_at, detector.landed_at
    assert math.isfinite(touchdown) and math.isfinite(landed)
    assert abs((landed - touchdown) - delay) < 1e-6  # on PX4's own delay, not at the ground contact
    assert abs((disarmed_at - landed) - 2.0) <= 0.1 + 1e-6  # COM_DISARM_LAND after landed (10 Hz timers)
    # LANDING until the detector's landed, then ON_GROUND (the recorded runs: 4 -> 1, nothing between)
    states = _landed_states(gcs)
    assert states[-2:] == [mavlink.MAV_LANDED_STATE_LANDING, mavlink.MAV_LANDED_STATE_ON_GROUND], states
    # once disarmed: OFFBOARD, the last mode the user selected (RTL prevents arming, so it is not kept)
    gcs.wait_mode(1, OFFBOARD, 5)
    assert not gcs.armed(1)
    # PX4 refuses to arm in OFFBOARD without a setpoint stream, and arms with one
    assert gcs.arm(1) == mavlink.MAV_RESULT_DENIED and not v.armed
    assert any("no offboard signal" in t for t in gcs.statustext[1]), gcs.statustext[1]
    gcs.stream(1, lambda: gcs.position_target(1, POSITION_MASK, (0.0, 0.0, -2.0)))
    gcs.wait(lambda: v.setpoint_fresh(), 10, "setpoint stream")
    assert gcs.arm(1) == 0 and v.armed
    gcs.stream(1, None)
    assert gcs.arm(1, arm=False, force=True) == 0  # it lifts off for the setpoint: not landed, so forced


def test_offboard_loss_rtl_and_takeoff_land_return_to_the_users_mode(make_fleet: Any) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    v = fleet.vehicles[0]
    # a failsafe RTL (offboard loss, COM_OBL_RC_ACT 0 without RC) does not change the user's intention: OFFBOARD
    _take_off(gcs, fleet)
    x0 = v.arrays.position(v.index)
    gcs.stream(1, lambda: gcs.position_target(1, POSITION_MASK, (x0[0], x0[1], x0[2])))
    gcs.wait(lambda: gcs.offboard(1), 30, "OFFBOARD")
    gcs.stream(1, None)
    gcs.wait_mode(1, RTL, 30)
    assert v.failsafe
    _wait_disarmed(gcs, fleet)
    gcs.wait_mode(1, OFFBOARD, 5)
    # Hold selected, Takeoff (ends in Hold, which the commander takes as the user's), Land: Hold after the disarm
    assert gcs.set_mode(1, 4, 3) == 0
    gcs.wait_mode(1, HOLD, 5)
    _take_off(gcs, fleet)
    assert gcs.command(1, mavlink.MAV_CMD_NAV_LAND, *([math.nan] * 7)) == 0
    gcs.wait_mode(1, LAND, 10)
    _wait_disarmed(gcs, fleet)
    gcs.wait_mode(1, HOLD, 5)


def test_a_client_arming_for_takeoff_leaves_offboard_first(make_fleet: Any) -> None:
    """The agent's arm (control.arm_for_takeoff) on a vehicle that reads OFFBOARD disarmed (as after an RTL from
    OFFBOARD) selects Hold first: PX4 would refuse to arm there without a setpoint stream."""
    fleet, gcs, ports = make_fleet(1, speed=2.0)
    v = fleet.vehicles[0]
    gcs.wait_heartbeat(1)
    gcs.stream(1, lambda: gcs.position_target(1, POSITION_MASK, (0.0, 0.0, -2.0)))
    gcs.wait(lambda: gcs.offboard(1), 30, "OFFBOARD while disarmed")
    gcs.stream(1, None)
    gcs.wait(lambda: not v.setpoint_fresh() and v.personality.preflight_ok(), 30, "stream stale, preflight done")
    assert gcs.mode(1) == OFFBOARD and not v.armed
    with VehicleLink(f"udpin:127.0.0.1:{ports['base_port']}") as link:
        link.wait_vehicle(60.0, need_position=False)
        control.arm_for_takeoff(link)
    gcs.wait(lambda: gcs.armed(1) and gcs.mode(1) == HOLD, 10, f"armed in Hold (mode {gcs.mode(1):#x})")
