"""PX4's orbit mode (DO_ORBIT, ORBIT_EXECUTION_STATUS) and follow-me (AUTO.FOLLOW_TARGET, FOLLOW_TARGET), driven with
pymavlink over real UDP."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS

from flycam_sitl.adapters.mavlink.follow import FollowTargetError, TargetFix, decode_follow_target
from flycam_sitl.adapters.mavlink.geo import LocalFrame, offset_to_latlon
from flycam_sitl.apps.sitl.personality.px4.follow import TargetEstimator
from flycam_sitl.apps.sitl.personality.px4.orbit import sanitize

ORBIT, FOLLOW, HOLD = 0x1030000, 0x8040000, 0x3040000
DENIED, TEMP_REJECTED = 2, 1


def test_orbit_limits_as_px4() -> None:
    assert sanitize(0.2, 1.0, 1000.0) == (1.0, 1.0)  # radius at least 1 m
    assert sanitize(5000.0, -3.0, 1000.0) == (1000.0, -3.0)  # MC_ORBIT_RAD_MAX; the sign of the speed is kept
    assert sanitize(50.0, 25.0, 1000.0) == (50.0, 10.0)  # at most 10 m/s
    r, v = sanitize(2.0, -9.0, 1000.0)
    assert r == 2.0 and v == pytest.approx(-2.0)  # v^2 < 2 m/s^2 r: the speed gives way


def test_target_estimator_gains_throttle_and_stale() -> None:
    est = TargetEstimator()
    est.fuse(TargetFix((10.0, 0.0, 0.0), (1.0, 0.0, 0.0)), 0.0, 0.1)
    e = est.predict(1.0)
    assert e is not None and e.pos == pytest.approx((11.0, 0.0, 0.0))  # predicted with its velocity
    est.fuse(TargetFix((13.0, 0.0, 0.0), (1.0, 0.0, 0.0)), 1.0, 0.1)  # 2 m ahead of the prediction
    e = est.predict(1.0)
    assert e is not None and e.pos[0] == pytest.approx(11.0 + 0.9 * 2.0)  # G = 1 - beta^3 = 1 - RS
    assert e.vel[0] > 1.0  # the innovation also raised the velocity (H gain), the report pulled it back
    before = e.pos
    est.fuse(TargetFix((50.0, 0.0, 0.0), None), 1.2, 0.1)  # within 0.5 s of the last position fusion: not fused
    assert est.predict(1.2).pos[0] == pytest.approx(before[0] + e.vel[0] * 0.2)  # type: ignore[union-attr]
    late = est.predict(5.0)
    assert late is not None and late.vel == (0.0, 0.0, 0.0)  # 3 s without a report: it stops moving


def test_follow_target_decoding_refuses_bad_reports() -> None:
    f = LocalFrame(47.0, 8.0, 400.0)
    ok = mavlink.MAVLink_follow_target_message(0, 3, 470000000, 80000000, 410.0, [1.0, 2.0, 0.0], [0.0] * 3,
                                               [1.0, 0, 0, 0], [0.0] * 3, [0.0] * 3, 0)  # fmt: skip
    fix = decode_follow_target(ok, f)
    assert fix.position == pytest.approx((0.0, 0.0, -10.0)) and fix.velocity == (1.0, 2.0, 0.0)
    ok.est_capabilities = 1  # position only
    assert decode_follow_target(ok, f).velocity is None
    for field, value in (("lat", 910000000), ("lon", -1810000000), ("alt", math.nan), ("alt", 1e6)):
        bad = mavlink.MAVLink_follow_target_message(0, 3, 470000000, 80000000, 410.0, [1.0, 2.0, 0.0], [0.0] * 3,
                                                    [1.0, 0, 0, 0], [0.0] * 3, [0.0] * 3, 0)  # fmt: skip
        setattr(bad, field, value)
        with pytest.raises(FollowTargetError):
            decode_follow_target(bad, f)
    ok.est_capabilities = 3
    ok.vel = [math.inf, 0.0, 0.0]
    with pytest.raises(FollowTargetError):
        decode_follow_target(ok, f)


def latlon(v: Any, north: float, east: float) -> tuple[float, float]:
    f = v.local_frame
    lat, lon = offset_to_latlon(f.lat0, f.lon0, f.north0 + north, f.east0 + east)
    return float(lat), float(lon)


def take_off(gcs: MockGCS, v: Any, alt: float) -> None:
    gcs.wait_heartbeat(1)
    gcs.wait(lambda: gcs.arm(1) == 0, 5, "armed after the preflight window")
    assert gcs.command(1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, v.home_alt + alt) == 0
    gcs.wait(lambda: gcs.get(1, "HEARTBEAT").custom_mode == HOLD and gcs.local(1)[2] < -alt + 0.3, 20, "takeoff")


def sample(fleet: Any, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and heading of vehicle 0 every 20 ms of wall time for ``seconds`` of sim time."""
    clock = fleet.vehicles[0].clock
    end = clock() + seconds
    xs, vs, yaws = [], [], []
    while clock() < end:
        xs.append(fleet.arrays.state.x[0].copy())
        vs.append(fleet.arrays.state.v[0].copy())
        yaws.append(fleet.arrays.yaw(0))
        time.sleep(0.02)
    return np.array(xs), np.array(vs), np.array(yaws)


def orbit(gcs: MockGCS, radius: float, speed: float, yaw: float, lat: float, lon: float, alt: float) -> int:
    return gcs.command(1, mavlink.MAV_CMD_DO_ORBIT, radius, speed, yaw, math.nan, lat, lon, alt)


def check_circle(fleet: Any, centre: tuple[float, float], radius: float, speed: float, sign: float) -> np.ndarray:
    x, v, yaw = sample(fleet, 8.0)
    rel = x[:, :2] - np.array(centre)
    r = np.hypot(rel[:, 0], rel[:, 1])
    speeds = np.hypot(v[:, 0], v[:, 1])
    print(f"orbit r={radius} v={speed}: radius {r.min():.2f}..{r.max():.2f}, speed {speeds.mean():.2f}")
    assert np.all(np.abs(r - radius) < 1.0), (r.min(), r.max())  # radius held within 1 m
    assert abs(float(np.mean(speeds)) - speed) < 0.3  # speed as requested
    cross = rel[:, 0] * v[:, 1] - rel[:, 1] * v[:, 0]  # > 0: north -> east, clockwise seen from above
    assert np.all(np.sign(cross) == sign)
    assert np.all(np.isfinite(x)) and np.ptp(x[:, 2]) < 0.5  # altitude held
    return np.asarray(np.remainder(np.arctan2(-rel[:, 1], -rel[:, 0]) - yaw + np.pi, 2 * np.pi) - np.pi)


@pytest.mark.slow
def test_orbit_radius_speed_direction_status_and_bad_params(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    v = fleet.vehicles[0]
    lat, lon = latlon(v, 12.0, 0.0)
    gcs.wait_heartbeat(1)
    assert orbit(gcs, 5.0, 2.0, 0, lat, lon, math.nan) == TEMP_REJECTED  # on the ground
    take_off(gcs, v, 6.0)
    gcs.keep.add("ORBIT_EXECUTION_STATUS")
    # bad parameters: DENIED, nothing changes
    assert orbit(gcs, math.inf, 2.0, 0, lat, lon, math.nan) == DENIED
    assert orbit(gcs, 5.0, -2.0, 0, lat, lon, math.nan) == DENIED
    assert orbit(gcs, 5.0, 2.0, 9, lat, lon, math.nan) == DENIED
    assert orbit(gcs, 5.0, 2.0, 0, 95.0, lon, math.nan) == DENIED
    assert orbit(gcs, 5.0, 2.0, 0, lat, lon, v.home_alt - 20.0) == DENIED  # centre under the ground
    assert gcs.mode(1) == HOLD and not gcs.get(1, "ORBIT_EXECUTION_STATUS")
    # clockwise, 6 m at 3 m/s, facing the centre, at 8 m
    assert orbit(gcs, 6.0, 3.0, 0, lat, lon, v.home_alt + 8.0) == 0
    gcs.wait(lambda: gcs.mode(1) == ORBIT, 2, "orbit mode in the HEARTBEAT")
    s = gcs.wait(lambda: gcs.get(1, "ORBIT_EXECUTION_STATUS"), 3, "ORBIT_EXECUTION_STATUS")
    assert (s.radius, s.frame) == (6.0, mavlink.MAV_FRAME_GLOBAL)
    assert abs(s.x - lat * 1e7) <= 1 and abs(s.y - lon * 1e7) <= 1 and abs(s.z - (v.home_alt + 8.0)) < 0.01
    gcs.wait(lambda: abs(math.hypot(gcs.local(1)[0] - 12.0, gcs.local(1)[1]) - 6.0) < 0.5 and
             abs(gcs.local(1)[2] + 8.0) < 0.3, 30, "on the circle")  # fmt: skip
    time.sleep(1.0)  # settle (4 s of sim time)
    err = check_circle(fleet, (12.0, 0.0), 6.0, 3.0, 1.0)
    assert np.all(np.abs(err) < math.radians(15))  # front to the centre
    # counter-clockwise (negative radius), speed kept, heading held
    assert orbit(gcs, -5.0, math.nan, 1, math.nan, math.nan, math.nan) == 0
    gcs.wait(lambda: gcs.get(1, "ORBIT_EXECUTION_STATUS").radius == -5.0, 3, "status radius -5")
    time.sleep(2.5)
    check_circle(fleet, (12.0, 0.0), 5.0, 3.0, -1.0)
    # too fast for the radius: PX4 lowers the speed to sqrt(2 r)
    assert orbit(gcs, 4.0, 9.0, 0, math.nan, math.nan, math.nan) == 0
    time.sleep(4.0)
    check_circle(fleet, (12.0, 0.0), 4.0, math.sqrt(8.0), 1.0)
    # leaving: any other mode; the status stops
    assert gcs.set_mode(1, 4, 3) == 0
    gcs.wait(lambda: gcs.mode(1) == HOLD, 2, "hold")
    time.sleep(0.5)
    with gcs._lock:
        gcs.messages.clear()
    time.sleep(1.0)
    assert not any(m.get_type() == "ORBIT_EXECUTION_STATUS" for m in gcs.messages)
    # DO_SET_MODE POSCTL.ORBIT: PX4's defaults, 1 m around where the vehicle is, 1 m/s
    here = gcs.local(1)
    assert gcs.set_mode(1, 3, 1) == 0
    gcs.wait(lambda: gcs.mode(1) == ORBIT and gcs.get(1, "ORBIT_EXECUTION_STATUS").radius == 1.0, 3, "default orbit")
    time.sleep(2.0)
    assert math.dist(gcs.local(1)[:2], here[:2]) < 2.0
    assert np.all(np.isfinite(fleet.arrays.state.x[0])) and not v.crashed


def target(v: Any, t0: float, start: tuple[float, float], vel: tuple[float, float]) -> Any:
    """A FOLLOW_TARGET at start + vel * (sim time - t0), on the ground, reporting its velocity."""
    t = v.clock() - t0
    lat, lon = latlon(v, start[0] + vel[0] * t, start[1] + vel[1] * t)
    return mavlink.MAVLink_follow_target_message(int(t * 1000), 3, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                 v.home_alt, [vel[0], vel[1], 0.0], [0.0] * 3, [1.0, 0, 0, 0],
                                                 [0.0] * 3, [0.0] * 3, 0)  # fmt: skip


@pytest.mark.slow
def test_follow_target_keeps_distance_height_angle_and_holds_on_timeout(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(1, speed=4.0)
    v = fleet.vehicles[0]
    gcs.wait_heartbeat(1)
    assert gcs.set_mode(1, 4, 8) == TEMP_REJECTED  # on the ground
    take_off(gcs, v, 8.0)
    assert gcs.set_mode(1, 4, 8) == 0
    gcs.wait(lambda: gcs.mode(1) == FOLLOW, 2, "follow mode")
    x0 = gcs.local(1)
    time.sleep(0.5)  # no target yet: holds
    assert math.dist(gcs.local(1), x0) < 0.3
    # malformed reports are refused, the vehicle stays where it is
    bad = target(v, v.clock(), (10.0, 0.0), (0.0, 0.0))
    bad.lat = 95 * 10**7
    gcs.send(1, bad)
    time.sleep(0.3)
    assert math.dist(gcs.local(1), x0) < 0.3 and gcs.mode(1) == FOLLOW
    # a target walking north at 1.5 m/s from 10 m north: the vehicle keeps 8 m behind it, 8 m up
    t0 = v.clock()
    gcs.stream(1, lambda: target(v, t0, (10.0, 0.0), (1.5, 0.0)))
    time.sleep(6.0)  # 24 s of sim time
    x, vel, yaw = sample(fleet, 6.0)
    tgt_n = 10.0 + 1.5 * (v.clock() - t0)
    gap = tgt_n - x[-1, 0]
    assert abs(gap - 8.0) < 1.5 and abs(x[-1, 1]) < 1.0  # behind the target (FLW_TGT_FA 180), FLW_TGT_DST
    assert np.all(np.abs(x[:, 2] + 8.0) < 0.5)  # FLW_TGT_HT above home
    assert abs(float(np.mean(vel[:, 0])) - 1.5) < 0.3  # moving with it
    assert np.all(np.abs(yaw) < math.radians(15))  # facing it (north)
    # FLW_TGT_FA 90: to the target's right (east of a target walking north), turning round it
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, b"FLW_TGT_FA", 90.0, 9))
    gcs.wait(lambda: v.params["FLW_TGT_FA"] == 90.0, 2, "FLW_TGT_FA set")
    time.sleep(3.0)  # 12 s of sim time
    x = fleet.arrays.state.x[0]
    tgt_n = 10.0 + 1.5 * (v.clock() - t0)
    assert abs(x[1] - 8.0) < 1.5 and abs(x[0] - tgt_n) < 2.0, (x, tgt_n)
    # the reports stop: after 3 s the estimate stops and the vehicle holds
    gcs.stream(1, None)
    t_stop = v.clock()  # 8 s of sim time (2 s of wall time at speed 4 when the machine keeps up): stopped, braked
    gcs.wait(lambda: v.clock() - t_stop >= 8.0, 60, "8 s of sim time after the last report")
    x, vel, _ = sample(fleet, 3.0)
    assert np.all(np.hypot(vel[:, 0], vel[:, 1]) < 0.3) and np.ptp(x[:, 0]) < 0.5
    assert gcs.mode(1) == FOLLOW and np.all(np.isfinite(x)) and not v.crashed
