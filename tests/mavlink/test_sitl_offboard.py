"""Offboard semantics: type_mask decoding (pure) and the resulting flight (real sockets)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.offboard import (
    KIND_ACCELERATION,
    KIND_ATTITUDE,
    KIND_POSITION,
    KIND_RATES,
    KIND_VELOCITY,
    SetpointError,
    decode_attitude_target,
    decode_position_target,
)
from flycam_sitl.core import setpoint as spm

IGN_ACC = 64 | 128 | 256


def _pt(mask, pos=(1.0, 2.0, -3.0), vel=(0.5, -0.5, 0.1), acc=(0.2, 0.0, 0.0), yaw=0.3, yaw_rate=0.1, frame=1):
    return mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, *pos, *vel, *acc, yaw, yaw_rate)


def test_type_mask_kinds_and_fields():
    cur = (10.0, 20.0, -5.0)
    t = decode_position_target(_pt(2552), lambda: (cur, 0.0))  # MAVSDK position + yaw
    assert t.kind == KIND_POSITION and t.position == (1.0, 2.0, -3.0) and t.velocity == (0, 0, 0)
    assert t.yaw == pytest.approx(0.3) and t.yaw_rate is None and not t.has_velocity
    t = decode_position_target(_pt(2503), lambda: (cur, 0.0))  # velocity + yaw
    assert t.kind == KIND_VELOCITY and t.pos_used == (False, False, False) and t.velocity == (0.5, -0.5, 0.1)
    t = decode_position_target(_pt(2496), lambda: (cur, 0.0))  # position + velocity + yaw
    assert t.kind == KIND_POSITION and t.has_velocity and t.acceleration == (0, 0, 0)
    t = decode_position_target(_pt(1 | 2 | 4 | 8 | 16 | 32 | 1024), lambda: (cur, 0.0))  # acceleration only + yaw rate
    assert t.kind == KIND_ACCELERATION and t.acceleration == (0.2, 0.0, 0.0) and t.yaw is None
    assert t.yaw_rate == pytest.approx(0.1)
    # xy velocity with z position (a common ROS pattern)
    mask = 1 | 2 | 32 | IGN_ACC | 1024 | 2048
    t = decode_position_target(_pt(mask), lambda: (cur, 0.0))
    assert t.kind == KIND_VELOCITY and t.pos_used == (False, False, True) and t.position[2] == -3.0
    assert t.velocity == (0.5, -0.5, 0.0) and t.yaw is None and t.yaw_rate is None


def test_frames_rotate_and_offset():
    cur = (10.0, 20.0, -5.0)
    yaw = math.pi / 2  # facing east
    t = decode_position_target(_pt(2503, vel=(1.0, 0.0, 0.0), frame=8), lambda: (cur, yaw))  # BODY_NED: forward = east
    assert t.velocity == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    t = decode_position_target(_pt(2552, pos=(1.0, 0.0, -1.0), frame=7), lambda: (cur, yaw))  # LOCAL_OFFSET_NED
    assert t.position == pytest.approx((11.0, 20.0, -6.0))
    t = decode_position_target(_pt(2552, pos=(1.0, 0.0, -1.0), frame=9), lambda: (cur, yaw))  # BODY_OFFSET_NED
    assert t.position == pytest.approx((10.0, 21.0, -6.0))


@pytest.mark.parametrize(
    "msg, why",
    [
        (_pt(2552, pos=(math.nan, 0, -1)), "not finite"),
        (_pt(2503, vel=(math.inf, 0, 0)), "not finite"),
        (_pt(2552, pos=(1e6, 0, -1)), "beyond"),
        (_pt(2503, vel=(100.0, 0, 0)), "beyond"),
        (_pt(2552 | 512), "FORCE_SET"),
        (_pt(0xFFF & ~1024 & ~512), "no position"),
        (_pt(2552, frame=3), "coordinate_frame"),
        (_pt(2552, yaw=math.nan), "yaw"),
        (_pt(2496 & ~2048, yaw_rate=1e9), "yaw_rate"),
    ],
)
def test_malformed_position_targets_refused(msg, why):
    with pytest.raises(SetpointError, match=why):
        decode_position_target(msg, lambda: ((0.0, 0.0, 0.0), 0.0))


def test_force_set_as_arducopter_takes_it():
    """ArduCopter's GCS_Mavlink.cpp refuses FORCE_SET only together with an acceleration; PX4 always."""
    pose = lambda: ((0.0, 0.0, 0.0), 0.0)  # noqa: E731
    t = decode_position_target(_pt(0x0FF8), pose, force_set_ok=True)  # position only, FORCE_SET (scripts send it)
    assert t.kind == KIND_POSITION and not t.has_velocity and not t.has_acceleration
    t = decode_position_target(_pt(0x0FC7), pose, force_set_ok=True)  # velocity only, FORCE_SET
    assert t.kind == KIND_VELOCITY and t.velocity == (0.5, -0.5, 0.1) and not t.has_acceleration
    with pytest.raises(SetpointError, match="with an acceleration"):
        decode_position_target(_pt(0x0FF8 & ~IGN_ACC), pose, force_set_ok=True)
    for mask in (0x0FF8, 0x0FC7):
        with pytest.raises(SetpointError, match="FORCE_SET not supported"):
            decode_position_target(_pt(mask), pose)


def _att(mask, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust=0.5):
    return mavlink.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), *rates, thrust)


def test_attitude_targets():
    t = decode_attitude_target(_att(7, q=(1.2, 0.0, 0.0, 0.0)))  # attitude, rates ignored; q normalized
    assert t.kind == KIND_ATTITUDE and t.quaternion == (1.0, 0.0, 0.0, 0.0) and t.thrust == 0.5
    t = decode_attitude_target(_att(128, rates=(0.1, 0.2, 0.3)))
    assert t.kind == KIND_RATES and t.body_rates == (0.1, 0.2, 0.3)
    for bad in (_att(7, thrust=1.5), _att(7, thrust=math.nan), _att(7, q=(0.0, 0.0, 0.0, 0.0)),
                _att(7 | 64), _att(128 | 7), _att(128, rates=(math.inf, 0, 0))):  # fmt: skip
        with pytest.raises(SetpointError):
            decode_attitude_target(bad)


def _airborne(make_fleet, speed=4.0):  # type: ignore[no-untyped-def]
    fleet, gcs, _ = make_fleet(1, speed=speed)
    gcs.wait_heartbeat(1)
    assert gcs.arm(1) == 0 and gcs.command(1, 22, *[math.nan] * 7) == 0
    gcs.wait(lambda: fleet.vehicles[0].mode.name == "HOLD" and fleet.arrays.position(0)[2] < -2.4, 15, "takeoff")
    return fleet, gcs


def test_propagation_flag_and_parameter(make_fleet):
    fleet, gcs = _airborne(make_fleet)
    gcs.stream(1, lambda: gcs.position_target(1, 2496, (0.0, 0.0, -2.5), vel=(0.5, 0.0, 0.0)))
    assert gcs.wait(lambda: gcs.offboard(1), 5)
    # with the envelope (PX4's default) the OFFBOARD command is what propagates: envelope.extrapolate (the setpoint
    # row's PROPAGATE is rewritten by the envelope every frame, so between frames it shows the message's flag only
    # on the per-message inbound path)
    extrapolating = fleet.arrays.envelope.extrapolate
    gcs.wait(lambda: extrapolating[0], 3, "propagating")
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"FC_SP_PROPAGATE", 0.0, 6))  # bytewise 0 == 0.0
    gcs.wait(lambda: not extrapolating[0], 3, "not propagating")
    # velocity-only always propagates (the reference must move)
    gcs.stream(1, lambda: gcs.position_target(1, 2503, vel=(0.5, 0.0, 0.0)))
    gcs.wait(lambda: extrapolating[0], 3, "velocity propagates")
    gcs.stream(1, None)


def test_yaw_rate_and_attitude_and_rates_fly(make_fleet):
    fleet, gcs = _airborne(make_fleet)
    # velocity zero, yaw ignored, yaw rate 0.5 rad/s: heading turns
    mask = 1 | 2 | 4 | IGN_ACC | 1024
    gcs.stream(1, lambda: gcs.position_target(1, mask, yaw_rate=0.5))
    assert gcs.wait(lambda: gcs.offboard(1), 5)
    y0 = fleet.arrays.yaw(0)
    t0 = fleet.t
    gcs.wait(lambda: fleet.t - t0 > 2.0, 5)
    dyaw = math.remainder(fleet.arrays.yaw(0) - y0, 2 * math.pi)
    assert 0.5 * (fleet.t - t0) * 0.7 < dyaw < 0.5 * (fleet.t - t0) * 1.3
    # attitude + hover thrust, 5 deg roll: accelerates east, keeps roughly its altitude
    a = fleet.airframe
    hover = a.mass * a.gravity / (4 * a.rotor_max_thrust)
    roll = math.radians(5)
    q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    y = fleet.arrays.yaw(0)
    qz = (math.cos(y / 2), 0.0, 0.0, math.sin(y / 2))
    qq = (
        qz[0] * q[0] - qz[3] * q[3],
        qz[0] * q[1] - qz[3] * q[2],
        qz[0] * q[2] + qz[3] * q[1],
        qz[3] * q[0] + qz[0] * q[3],
    )  # yaw then roll (Hamilton product)
    thrust = hover / math.cos(roll)
    gcs.stream(1, lambda: mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, list(qq), 0, 0, 0, thrust))
    t0 = fleet.t
    gcs.wait(lambda: fleet.t - t0 > 1.5, 5)
    st = fleet.arrays.state
    right = np.array([-math.sin(y), math.cos(y), 0.0])  # body right axis (roll right -> accelerate right)
    assert float(st.v[0] @ right) > 0.5
    assert abs(st.v[0, 2]) < 0.5
    assert fleet.arrays.setpoint.data[0, spm.MODE] == spm.Mode.ATTITUDE
    # body rates: yaw at 0.8 rad/s
    gcs.stream(1, lambda: mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0.8, hover))
    gcs.wait(lambda: fleet.arrays.setpoint.data[0, spm.MODE] == spm.Mode.RATES, 3, "rates mode")
    gcs.wait(lambda: abs(fleet.arrays.state.omega[0, 2] - 0.8) < 0.05, 5, "yaw rate tracked")
    gcs.stream(1, None)
    assert np.isfinite(fleet.arrays.state.data).all()


def test_rtl_returns_home_and_lands(make_fleet):
    fleet, gcs = _airborne(make_fleet, speed=6.0)
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 4.0, 9))
    gcs.stream(1, lambda: gcs.position_target(1, 2552, (6.0, -4.0, -3.0)))
    assert gcs.wait(lambda: gcs.offboard(1), 5)
    gcs.wait(lambda: math.dist(fleet.arrays.position(0), (6, -4, -3)) < 0.3, 15, "away from home")
    v = fleet.vehicles[0]
    legs: list[tuple[str, float, float]] = []  # per frame: RTL leg, distance from home, altitude

    def record(_t: float, f: Any) -> None:
        x = f.arrays.state.x[0]
        legs.append((v.personality.rtl_phase.name, math.hypot(x[0], x[1]), -float(x[2])))

    fleet.add_observer(record)
    assert gcs.command(1, 20) == 0
    gcs.stream(1, None)
    gcs.wait(lambda: fleet.arrays.position(0)[2] < -3.8, 10, "climb to RTL_RETURN_ALT")
    gcs.wait(lambda: not v.armed, 30, "landed home and disarmed")
    x = fleet.arrays.position(0)
    assert math.hypot(x[0], x[1]) < 0.3 and abs(x[2]) < 1e-6
    # PX4 accepts the return leg once the vehicle is within NAV_ACC_RAD (2 m) of home and NAV_MC_ALT_RAD of the
    # return altitude, and lands from there while it still brakes over home (not once its trajectory has settled)
    first_land = next(i for i, (leg, _, _) in enumerate(legs) if leg == "LAND")
    _, dist, alt = legs[first_land]
    assert 0.5 < dist <= 2.0 and abs(alt - 4.0) <= 0.8, legs[first_land]
    assert legs[first_land - 1][0] == "RETURN"


def test_global_int_position_target(make_fleet):
    fleet, gcs = _airborne(make_fleet)
    fleet2_home = gcs.get(1, "HOME_POSITION") or gcs.wait(lambda: gcs.get(1, "HOME_POSITION"), 5, "home")
    lat = fleet2_home.latitude + int(round(math.degrees(4.0 / 6_378_137.0) * 1e7))  # 4 m north of home
    msg = lambda: mavlink.MAVLink_set_position_target_global_int_message(  # noqa: E731
        0, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 2552, lat, fleet2_home.longitude, 3.0,
        0, 0, 0, 0, 0, 0, 0.0, 0.0)  # fmt: skip
    gcs.stream(1, msg)
    assert gcs.wait(lambda: gcs.offboard(1), 5)
    gcs.wait(lambda: math.dist(fleet.arrays.position(0), (4.0, 0.0, -3.0)) < 0.15, 10, "4 m north, 3 m up")
    bad = mavlink.MAVLink_set_position_target_global_int_message(0, 1, 1, 6, 2552, 10**9, 0, 3.0, *[0] * 6, 0, 0)
    n_bad = fleet.vehicles[0].counts["bad_setpoint"]
    gcs.send(1, bad)
    gcs.wait(lambda: fleet.vehicles[0].counts["bad_setpoint"] > n_bad, 3, "lat out of range refused")
    gcs.stream(1, None)


def test_do_reposition_goto(make_fleet):
    fleet, gcs = _airborne(make_fleet, speed=6.0)
    home = gcs.wait(lambda: gcs.get(1, "HOME_POSITION"), 5, "home")
    dlat = int(round(math.degrees(-5.0 / 6_378_137.0) * 1e7))  # 5 m south
    gcs.acks.clear()
    cmd = mavlink.MAVLink_command_int_message(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, 192, 0, 0, -1, 1, 0, math.nan,
                                              home.latitude + dlat, home.longitude, 488.0 + 4.0)  # fmt: skip
    gcs.send(1, cmd)
    gcs.wait(lambda: any(a.command == 192 and a.result == 0 for a in gcs.acks), 3, "reposition accepted")
    gcs.wait(lambda: math.dist(fleet.arrays.position(0), (-5.0, 0.0, -4.0)) < 0.15, 15, "at the goto point")
    assert fleet.vehicles[0].mode.name == "HOLD"
    bad = mavlink.MAVLink_command_int_message(1, 1, 6, 192, 0, 0, -1, 1, 0, math.nan, 10**9, 0, 5.0)
    gcs.acks.clear()
    gcs.send(1, bad)
    gcs.wait(lambda: any(a.command == 192 and a.result == 2 for a in gcs.acks), 3, "bad lat denied")


def _reposition_int(gcs, home, north_m: float, alt_above_home: float):  # type: ignore[no-untyped-def]
    dlat = int(round(math.degrees(north_m / 6_378_137.0) * 1e7))
    return mavlink.MAVLink_command_int_message(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, 192, 0, 0, -1, 1, 0, math.nan,
                                               home.latitude + dlat, home.longitude,
                                               home.altitude / 1000.0 + alt_above_home)  # fmt: skip


def test_do_reposition_from_the_ground_takes_off(make_fleet):
    """PX4 executes a DO_REPOSITION whenever armed (navigator: "only update the reposition setpoint if armed"; Loiter
    copies it into the setpoint, on the ground too): a setpoint above the vehicle makes mc_pos_control take off. So
    MAVSDK's goto example, which sends goto_location 1 s after takeoff (Hold, then DO_REPOSITION, while the take-off
    still spools up on the ground), flies to its point: here a shallow leg like the example's (40 m at 5 m up)."""
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    home = gcs.wait(lambda: gcs.get(1, "HOME_POSITION"), 10, "home")
    assert gcs.arm(1) == 0 and gcs.command(1, 22, *[math.nan] * 7) == 0 and gcs.set_mode(1, 4, 3) == 0
    assert fleet.vehicles[0].landed() and fleet.vehicles[0].mode.name == "HOLD"
    gcs.acks.clear()
    gcs.send(1, _reposition_int(gcs, home, -40.0, 5.0))
    acks = gcs.wait(lambda: [a.result for a in gcs.acks if a.command == 192], 5, "reposition ACK")
    assert acks[0] == 0, f"DO_REPOSITION on the ground: ACK {acks}"
    last = [fleet.arrays.position(0)]
    gcs.wait(lambda: math.dist(last.__setitem__(0, fleet.arrays.position(0)) or last[0], (-40.0, 0.0, -5.0)) < 0.3,
             90, f"at the goto point (last at {last[0]})")  # fmt: skip
    assert fleet.vehicles[0].mode.name == "HOLD" and not fleet.vehicles[0].landed()


def test_do_reposition_on_the_ground_at_ground_level_stays(make_fleet):
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    gcs.wait_heartbeat(1)
    home = gcs.wait(lambda: gcs.get(1, "HOME_POSITION"), 10, "home")
    assert gcs.arm(1) == 0
    gcs.acks.clear()
    gcs.send(1, _reposition_int(gcs, home, -5.0, 0.0))
    acks = gcs.wait(lambda: [a.result for a in gcs.acks if a.command == 192], 5, "reposition ACK")
    assert acks[0] == 0
    t_end = fleet.vehicles[0].clock() + 3.0
    gcs.wait(lambda: fleet.vehicles[0].clock() > t_end, 30, "3 s of sim time")
    x = fleet.arrays.position(0)
    assert fleet.vehicles[0].landed() and math.hypot(x[0], x[1]) < 0.3, f"moved on the ground to {x}"
