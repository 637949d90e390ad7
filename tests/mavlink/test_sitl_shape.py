"""The vehicle's shape after the split: routing table from the capabilities, the PX4 personality, one maths.

The maths tests keep the helpers that telemetry.py and offboard.py had before they used core/so3.py and
adapters/mavlink/geo.py, and prove the shared ones give the same wire output (or the same attitude).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import fleet_ports

from flycam_sitl.adapters.config.world import WorldSpec
from flycam_sitl.adapters.mavlink.geo import EARTH_RADIUS
from flycam_sitl.adapters.mavlink.telemetry import make_snapshot
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.battery import sim_battery_params
from flycam_sitl.apps.sitl.capabilities.base import Router, Target
from flycam_sitl.apps.sitl.parameters import AIRFRAME_PARAMS
from flycam_sitl.apps.sitl.personality import PERSONALITIES, PX4
from flycam_sitl.apps.sitl.personality.px4.battery import battery_specs
from flycam_sitl.apps.sitl.personality.px4.flight import RtlPhase
from flycam_sitl.apps.sitl.personality.px4.geofence import GEOFENCE_PARAMS
from flycam_sitl.apps.sitl.personality.px4.land_detector import LAND_DETECTOR_PARAMS
from flycam_sitl.apps.sitl.personality.px4.manual import MANUAL_PARAMS
from flycam_sitl.apps.sitl.personality.px4.params import PX4_PARAMS
from flycam_sitl.apps.sitl.world import world_params
from flycam_sitl.core.pos_params import PARAM_NAMES
from flycam_sitl.core.so3 import R_to_euler, R_to_quat, euler_to_R, quat_to_R, rot_z, rotate_z


# ------------------------------------------------------------------ the helpers as they were
def _old_quaternion(R: np.ndarray) -> np.ndarray:
    r00, r11, r22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    q = np.empty((R.shape[0], 4))
    q[:, 0] = 0.5 * np.sqrt(np.maximum(0.0, 1.0 + r00 + r11 + r22))
    q[:, 1] = np.copysign(0.5 * np.sqrt(np.maximum(0.0, 1.0 + r00 - r11 - r22)), R[:, 2, 1] - R[:, 1, 2])
    q[:, 2] = np.copysign(0.5 * np.sqrt(np.maximum(0.0, 1.0 - r00 + r11 - r22)), R[:, 0, 2] - R[:, 2, 0])
    q[:, 3] = np.copysign(0.5 * np.sqrt(np.maximum(0.0, 1.0 - r00 - r11 + r22)), R[:, 1, 0] - R[:, 0, 1])
    q /= np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    return q


def _old_euler(R: np.ndarray) -> np.ndarray:
    return np.stack([np.arctan2(R[:, 2, 1], R[:, 2, 2]), np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0)),
                     np.arctan2(R[:, 1, 0], R[:, 0, 0])], axis=1)  # fmt: skip


def _rotations(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    q = rng.normal(size=(n, 4))
    R = quat_to_R(q)
    # the awkward cases: identity, 180 deg about each axis, tiny angles, yaw only at +-pi
    special = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]),
               euler_to_R(1e-9, -1e-9, 3e-9), rot_z(math.pi), rot_z(-math.pi + 1e-12)]  # fmt: skip
    return np.concatenate([R, np.stack(special)])


def test_quaternion_from_so3_is_the_same_attitude_and_the_same_float32_on_the_wire():
    R = _rotations(5000)
    old, new = _old_quaternion(R), R_to_quat(R)
    assert np.all(new[:, 0] >= 0.0)
    # same attitude: q and -q are one rotation
    assert np.allclose(np.abs(np.einsum("ij,ij->i", old, new)), 1.0, atol=1e-12)
    # Shepperd's method rebuilds R to round-off; the old copysign method loses small components (sqrt of a
    # cancelled difference: ~1e-8 near identity), so where they differ the new one is the exact one
    assert np.allclose(quat_to_R(new), R, atol=1e-12)
    assert np.allclose(old, new, atol=1e-7)
    # on the wire (float32) they agree except for those lost small components and w = 0 turns (sign of q free)
    w_pos = old[:, 0] > 1e-6
    same = np.all(old[w_pos].astype(np.float32) == new[w_pos].astype(np.float32), axis=1)
    assert same.mean() > 0.99


def test_compiled_quaternions_are_the_numpy_definitions_bit_for_bit():
    """so3.R_to_quat (one compiled pass, only the selected branch) gives the bits of _R_to_quat_numpy (every branch
    evaluated and selected): random attitudes, each of Shepperd's four branches, ties (identity, half turns),
    near-singular and non-orthonormal matrices, NaN and inf, any leading shape."""
    from flycam_sitl.core.so3 import _R_to_quat_numpy

    rng = np.random.default_rng(11)
    q = rng.normal(size=(3000, 4))
    R = quat_to_R(q / np.linalg.norm(q, axis=1, keepdims=True))  # noqa: N806
    half_turns = [np.diag(d) for d in ([1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0])]
    odd = [np.eye(3), np.zeros((3, 3)), -np.eye(3), np.full((3, 3), np.nan), np.diag([np.inf, 1.0, 1.0]),
           np.diag([1.0, np.nan, 1.0]), np.diag([-1.0, -1.0, -1.0 + 1e-15])]  # fmt: skip
    R = np.concatenate([R, np.array(half_turns + odd), rng.normal(size=(500, 3, 3))])  # noqa: N806
    want = _R_to_quat_numpy(R)
    got = R_to_quat(R)
    assert got.shape == want.shape
    np.testing.assert_array_equal(got.view(np.uint64), want.view(np.uint64))
    np.testing.assert_array_equal(R_to_quat(R.reshape(13, -1, 3, 3)).view(np.uint64),
                                  want.reshape(13, -1, 4).view(np.uint64))  # fmt: skip
    assert R_to_quat(np.eye(3)).tolist() == [1.0, 0.0, 0.0, 0.0]


def test_compiled_clip_int_is_the_numpy_formula():
    """telemetry_home.clip_int's compiled pass gives what nan_to_num, rint, clip and the int64 cast give: random
    values over every snapshot field's range, exact halves (rounded to even), NaN, inf, huge values, each bound pair
    of the snapshot and one above zero (NaN -> 0 -> clipped to it); other inputs take the numpy formula itself."""
    from flycam_sitl.adapters.mavlink.telemetry_home import clip_int

    def numpy_formula(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
        return np.clip(np.rint(np.nan_to_num(a, nan=0.0, posinf=hi, neginf=lo)), lo, hi).astype(np.int64)

    rng = np.random.default_rng(4)
    a = np.concatenate([rng.normal(0, 1e9, 2000), rng.uniform(-1.0, 40000.0, 2000), np.arange(-40, 40) + 0.5,
                        [np.nan, np.inf, -np.inf, 1e300, -1e300, -0.0, 35998.5, 35999.5, 899_999_999.5]])  # fmt: skip
    for lo, hi in ((-900_000_000, 900_000_000), (-1_800_000_000, 1_800_000_000), (-(2**31) + 1, 2**31 - 1),
                   (0, 35999), (5, 9)):  # fmt: skip
        got = clip_int(a, lo, hi)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, numpy_formula(a, lo, hi))
    b = a[:60].reshape(20, 3)
    np.testing.assert_array_equal(clip_int(b, -5, 5), numpy_formula(b, -5, 5))  # 2-D: the formula


def test_euler_from_so3_matches_the_old_helper():
    R = _rotations(5000)
    assert np.allclose(np.stack(R_to_euler(R), axis=1), _old_euler(R), atol=1e-13, rtol=0)


def test_geodesy_from_geo_matches_the_old_projection_to_a_tenth_of_a_millimetre():
    lat0, lon0, alt0 = 47.397742, 8.545594, 488.0
    rng = np.random.default_rng(3)
    spawn = np.zeros((50, 3))
    spawn[:, :2] = rng.uniform(-300, 300, (50, 2))
    x = rng.uniform(-500, 500, (50, 3))
    R = np.broadcast_to(np.eye(3), (50, 3, 3)).copy()
    zeros = np.zeros((50, 3))
    s = make_snapshot(1.0, 0.0, (lat0, lon0, alt0), x, zeros, R, zeros, zeros, spawn, gravity=9.81)
    coslat = EARTH_RADIUS * math.cos(math.radians(lat0))
    lat = lat0 + np.degrees(spawn[:, 0] / EARTH_RADIUS) + np.degrees(x[:, 0] / EARTH_RADIUS)
    lon = lon0 + np.degrees(spawn[:, 1] / coslat) + np.degrees(x[:, 1] / coslat)
    assert np.max(np.abs(np.array(s.lat) - lat * 1e7)) <= 0.5 + 1e-6  # int degE7: at most the rounding
    assert np.max(np.abs(np.array(s.lon) - lon * 1e7)) <= 0.5 + 1e-6
    home_lat = np.rint((lat0 + np.degrees(spawn[:, 0] / EARTH_RADIUS)) * 1e7)
    assert np.array_equal(np.array(s.home_lat_e7), home_lat.astype(int))


def test_home_fields_follow_the_home_the_spawn_points_and_the_altitude_errors():
    """Kept from frame to frame (adapters/mavlink/telemetry._home_fields), the home fields are still those of the
    snapshot's own inputs: computed fresh, and again whenever the home, a spawn point or an origin error changes."""
    from flycam_sitl.adapters.mavlink.geo import offset_to_latlon

    n = 4
    zeros, R = np.zeros((n, 3)), np.repeat(np.eye(3)[None], n, axis=0)  # noqa: N806
    spawn = np.arange(3.0 * n).reshape(n, 3)
    home = (47.397742, 8.545594, 488.0)

    def want(home: tuple[float, float, float], spawn: np.ndarray, bias: np.ndarray) -> tuple[list[int], ...]:
        lat, lon = offset_to_latlon(home[0], home[1], spawn[:, 0], spawn[:, 1])
        return ([int(v) for v in np.rint(lat * 1e7)], [int(v) for v in np.rint(lon * 1e7)],
                [int(v) for v in np.rint((home[2] + bias) * 1000.0)])  # fmt: skip

    bias = np.zeros(n)
    for step in range(4):
        if step == 1:
            bias = np.array([0.0, 1.5, -2.25, 0.001])
        elif step == 2:
            spawn = spawn.copy()
            spawn[2, 1] += 10.0
        elif step == 3:
            home = (home[0], home[1] + 0.001, 500.0)
        for _ in range(2):  # the second frame reads the kept fields
            s = make_snapshot(float(step), 0.0, home, zeros, zeros, R, zeros, zeros, spawn, gravity=9.81,
                              alt_bias=bias)  # fmt: skip
            assert (s.home_lat_e7, s.home_lon_e7, s.home_alt_mm) == want(home, spawn, bias), step


def test_imu_reports_the_airframe_gravity():
    R = np.stack([np.eye(3), euler_to_R(0.0, 0.3, 1.0)])
    zeros = np.zeros((2, 3))
    s = make_snapshot(0.0, 0.0, (0.0, 0.0, 0.0), zeros, zeros, R, zeros, zeros, zeros, gravity=np.array([9.81, 3.7]))
    assert s.accel[0] == pytest.approx([0.0, 0.0, -9.81])
    assert s.accel[1] == pytest.approx((R[1].T @ np.array([0.0, 0.0, -3.7])).tolist())


def test_rotate_z_is_rot_z_applied():
    for yaw in (0.0, 0.7, -2.9, math.pi):
        v = (1.5, -2.0, 0.25)
        assert rotate_z(v, yaw) == pytest.approx((rot_z(yaw) @ np.array(v)).tolist(), abs=1e-15)


# ------------------------------------------------------------------ routing and personality
def test_router_refuses_duplicates_and_filters_targets():
    r = Router(sysid=3)
    seen: list[int] = []
    r.on_message(mavlink.MAVLINK_MSG_ID_PING, lambda m, li: seen.append(li))
    r.on_message(mavlink.MAVLINK_MSG_ID_SET_MODE, lambda m, li: seen.append(10 + li), Target.OWN)
    with pytest.raises(ValueError, match="twice"):
        r.on_message(mavlink.MAVLINK_MSG_ID_PING, lambda m, li: None)
    r.on_command(400, lambda c: 0)
    with pytest.raises(ValueError, match="twice"):
        r.on_command(400, lambda c: 0)
    assert r.route(mavlink.MAVLink_ping_message(0, 0, 0, 1), 1)  # broadcast
    assert not r.route(mavlink.MAVLink_ping_message(0, 0, 4, 1), 1)  # another system
    assert not r.route(mavlink.MAVLink_ping_message(0, 0, 3, 2), 1)  # another component
    assert r.route(mavlink.MAVLink_set_mode_message(3, 1, 0), 0)
    assert not r.route(mavlink.MAVLink_set_mode_message(0, 1, 0), 0)  # SET_MODE needs our sysid, as PX4
    assert not r.route(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), 0)  # nobody handles it
    assert seen == [1, 10] and r.counts["ignored_target"] == 3


def test_vehicle_routing_table_and_personality():
    cfg = FleetConfig(vehicles=1, **fleet_ports(1))
    with Fleet(cfg) as fleet:
        v = fleet.vehicles[0]
        assert isinstance(v.personality, PX4) and PERSONALITIES["px4"] is PX4
        routes = v.router.routes
        targeted = {m for m, r in routes.items() if r.target is Target.ANY}
        m = mavlink
        # exactly the messages the old vehicle filtered by target_system 0/own and target_component 0/1
        assert targeted == {
            m.MAVLINK_MSG_ID_COMMAND_LONG, m.MAVLINK_MSG_ID_COMMAND_INT, m.MAVLINK_MSG_ID_PARAM_SET,
            m.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, m.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
            m.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, m.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
            m.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT, m.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
            m.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, m.MAVLINK_MSG_ID_MISSION_COUNT, m.MAVLINK_MSG_ID_MISSION_ITEM_INT,
            m.MAVLINK_MSG_ID_MISSION_ITEM, m.MAVLINK_MSG_ID_MISSION_REQUEST_INT, m.MAVLINK_MSG_ID_MISSION_REQUEST,
            m.MAVLINK_MSG_ID_MISSION_ACK, m.MAVLINK_MSG_ID_PING, m.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,
            m.MAVLINK_MSG_ID_REQUEST_DATA_STREAM,  # registered for every vehicle; PX4 ignores it (no stream groups)
            m.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
            m.MAVLINK_MSG_ID_LOG_REQUEST_LIST, m.MAVLINK_MSG_ID_LOG_REQUEST_DATA, m.MAVLINK_MSG_ID_LOG_ERASE,
            m.MAVLINK_MSG_ID_LOG_REQUEST_END,  # capabilities/logs.py
        }  # fmt: skip
        assert routes[mavlink.MAVLINK_MSG_ID_TIMESYNC].target is Target.NONE
        assert routes[mavlink.MAVLINK_MSG_ID_HEARTBEAT].target is Target.NONE  # the clients' types (peers)
        assert routes[mavlink.MAVLINK_MSG_ID_SET_MODE].target is Target.OWN
        assert routes[mavlink.MAVLINK_MSG_ID_FOLLOW_TARGET].target is Target.NONE  # no target fields
        assert routes[mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL].target is Target.NONE  # its own `target` field
        assert len(routes) == len(targeted) + 5  # TIMESYNC, HEARTBEAT, SET_MODE, FOLLOW_TARGET, MANUAL_CONTROL
        assert set(v.router.dispatcher.handlers) == {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_DO_REPOSITION,
            mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_CONDITION_YAW,  # PX4 personality: UNSUPPORTED
            mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, mavlink.MAV_CMD_DO_ORBIT,
            mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, mavlink.MAV_CMD_INJECT_FAILURE,
            mavlink.MAV_CMD_PREFLIGHT_CALIBRATION,  # PX4 only (capabilities/calibration.py)
            mavlink.MAV_CMD_GET_HOME_POSITION,  # MAVProxy's request, answered as REQUEST_MESSAGE(HOME_POSITION)
        }  # fmt: skip
        hb = v.heartbeat()
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.custom_mode == (4 << 16) | (3 << 24)
        assert v.personality.rtl_phase is RtlPhase.START and v.mode.name == "HOLD"
        names = {s.name for s in v.params.specs}
        envelope = set(PARAM_NAMES) | {"FC_ENVELOPE"}  # personality/px4/envelope.py
        world = {s.name for s in world_params(WorldSpec())}  # SIM_*: the vehicle's world (docs/world.md)
        battery = {s.name for s in battery_specs(fleet.airframe) + sim_battery_params(fleet.config)}  # BAT1_*
        manual = {s.name for s in MANUAL_PARAMS}  # personality/px4/manual.py (sticks, RC loss, SYS_FAILURE_EN)
        fence = {s.name for s in GEOFENCE_PARAMS}  # personality/px4/geofence.py
        landing = {s.name for s in LAND_DETECTOR_PARAMS}  # personality/px4/land_detector.py (LNDMC_*)
        features = world | battery | manual | fence | landing
        assert names == {s.name for s in PX4_PARAMS} | envelope | set(AIRFRAME_PARAMS) | features
        assert "COM_OF_LOSS_T" in names


def test_non_finite_isolation_goes_through_disarm():
    """The fleet's isolation guard (apps/sitl/isolation.py) disarms through Vehicle.disarm: armed time counted,
    heartbeat announced (crashed: EMERGENCY until a reboot)."""
    fleet = Fleet(FleetConfig(vehicles=2, **fleet_ports(2)))
    try:
        v = fleet.vehicles[0]
        assert v.arm() == 1 and not v.armed  # TEMPORARILY_REJECTED: preflight checks not passed yet
        for _ in range(100):  # 1 s of sim time
            fleet.step_frame()
        assert v.arm() == 0 and v.armed
        for _ in range(10):
            fleet.step_frame()
        fleet.arrays.state.data[0, 0] = math.nan
        fleet.step_frame()
        assert not v.armed and v.mode.name == "HOLD" and not v.failsafe
        assert v.armed_total == pytest.approx(0.11, abs=1e-9)  # 11 frames of 10 ms armed
        assert v._announced == (v.mode, False, False, True, True)  # the disarm was announced (HEARTBEAT queued)
        assert v.isolated and v.crashed
        assert np.isfinite(fleet.arrays.state.data).all() and np.isfinite(fleet.arrays.setpoint.data).all()
        assert not fleet.vehicles[1].armed and fleet.vehicles[1].armed_total == 0.0
    finally:
        fleet.close()
