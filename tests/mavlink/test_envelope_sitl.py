"""PX4's position-control envelope in the SITL, flown over real UDP by a pymavlink ground station: the 50 m offboard
position step of the shared notes stays in PX4 SIH's envelope, FC_ENVELOPE = 0 restores the unfiltered Lee
controller, and MPC_* parameters set by PARAM_SET take effect at once."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import POS_YAW_MASK, VEL_YAW_MASK

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.mavlink.params import INT32, REAL32, decode_value, encode_value
from flycam_sitl.apps.sitl.arrays import FleetArrays
from flycam_sitl.core.state import VehicleState

HOLD = 0x3040000
OFFBOARD = 0x60000
ALT = 10.0


@dataclass
class Recorder:
    """Ground truth of vehicle 0 every frame, read from the fleet loop (times in sim seconds)."""

    t: list[float] = field(default_factory=list)
    x: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    tilt: list[float] = field(default_factory=list)

    def __call__(self, t: float, fleet) -> None:  # type: ignore[no-untyped-def]
        st = fleet.arrays.state
        self.t.append(t)
        self.x.append(st.x[0].copy())
        self.v.append(st.v[0].copy())
        self.tilt.append(math.degrees(math.acos(max(-1.0, min(1.0, float(st.R[0, 2, 2]))))))

    def since(self, t0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = len(self.tilt)  # the fleet thread appends t, x, v, tilt in that order
        t = np.array(self.t[:n])
        k = t >= t0
        return t[k] - t0, np.array(self.x[:n])[k], np.array(self.v[:n])[k], np.array(self.tilt[:n])[k]


def _param_set(gcs, name: str, value: float, ptype: int = REAL32) -> None:  # type: ignore[no-untyped-def]
    wire = encode_value(value, ptype)  # PX4 sends INT32 parameters byte-wise in the float field
    gcs.send(1, mavlink.MAVLink_param_set_message(1, 1, name.encode(), wire, ptype))
    gcs.wait(lambda: (p := gcs.get(1, "PARAM_VALUE")) is not None and p.param_id == name
             and abs(decode_value(p.param_value, ptype) - value) < 1e-4, 5, f"PARAM_VALUE {name}")  # fmt: skip


def _airborne_in_offboard(fleet, gcs) -> Recorder:  # type: ignore[no-untyped-def]
    """Take off to 10 m, switch to OFFBOARD holding there; returns the recorder (already recording)."""
    rec = Recorder()
    fleet.add_observer(rec)
    gcs.wait_heartbeat(1)
    assert gcs.arm(1) == 0
    assert gcs.command(1, 22, *([math.nan] * 6), fleet.config.home[2] + ALT) == 0
    gcs.wait(lambda: gcs.mode(1) == HOLD and abs(gcs.local(1)[2] + ALT) < 0.1, 30, "takeoff to 10 m")
    gcs.stream(1, lambda: gcs.position_target(1, POS_YAW_MASK, (0.0, 0.0, -ALT)))
    # PX4 ACCEPTs OFFBOARD at once but switches only once the setpoint stream is older than 1 s: ask until it shows
    gcs.wait(lambda: gcs.set_mode(1, 6) == 0 and gcs.mode(1) == OFFBOARD, 10, "OFFBOARD in the heartbeat")
    # PX4's TAKEOFF hands over to Hold NAV_MC_ALT_RAD below the altitude, still climbing: settle before going on
    gcs.wait(lambda: abs(float(fleet.arrays.state.v[0, 2])) < 0.03 and abs(fleet.arrays.position(0)[2] + ALT) < 0.05,
             30, "settled at 10 m in OFFBOARD")  # fmt: skip
    return rec


def _step(fleet, gcs, rec: Recorder, target: tuple[float, float, float], seconds: float):  # type: ignore[no-untyped-def]
    t0 = fleet.t
    gcs.stream(1, lambda: gcs.position_target(1, POS_YAW_MASK, target))
    gcs.wait(lambda: fleet.t >= t0 + seconds, seconds + 60, f"{seconds} s of flight to {target}")
    return rec.since(t0)


def test_50m_offboard_step_stays_in_px4s_envelope(make_fleet):
    fleet, gcs, _ = make_fleet(1, link="api", speed=4.0)
    rec = _airborne_in_offboard(fleet, gcs)
    target = (50.0, 0.0, -ALT)
    t, x, v, tilt = _step(fleet, gcs, rec, target, 14.0)
    hspeed = np.hypot(v[:, 0], v[:, 1])
    assert 9.5 * 0.85 <= hspeed.max() <= 9.6 * 1.15  # PX4 SIH: 9.5-9.6 m/s
    assert tilt.max() <= 47.0  # MPC_TILTMAX_AIR 45 deg
    assert np.abs(x[:, 2] + ALT).max() < 2.0  # altitude held within 2 m
    dist = np.linalg.norm(x - np.asarray(target), axis=1)
    t_in = float(t[np.flatnonzero(dist <= 1.0)[0]])
    assert 5.0 <= t_in <= 8.0  # PX4: within 1 m after ~7 s
    assert x[:, 0].max() - 50.0 < 2.5  # PX4: overshoot 1.9 m
    assert dist[-1] < 0.8 and dist[-1] < dist[t > 12.0][0]  # coming back from the overshoot (slow integrator)
    # then an 8 m descent: never faster than MPC_Z_VEL_MAX_DN (1.5 m/s; PX4 <= 1.55)
    t, x, v, tilt = _step(fleet, gcs, rec, (50.0, 0.0, -2.0), 10.0)
    assert 1.2 <= v[:, 2].max() <= 1.55
    assert abs(x[-1, 2] + 2.0) < 0.3


def test_switch_off_restores_the_unfiltered_controller(make_fleet):
    fleet, gcs, _ = make_fleet(1, link="api", speed=4.0)
    rec = _airborne_in_offboard(fleet, gcs)
    _param_set(gcs, "FC_ENVELOPE", 0, INT32)
    assert not fleet.arrays.envelope.active(0)
    t, x, v, tilt = _step(fleet, gcs, rec, (50.0, 0.0, -ALT), 3.0)
    hspeed = np.hypot(v[:, 0], v[:, 1])
    assert hspeed.max() > 13.0 and tilt.max() > 60.0  # the Lee controller alone on a 50 m error (no limits)
    # back on: the vehicle is caught and brought into the envelope again
    _param_set(gcs, "FC_ENVELOPE", 1, INT32)
    assert fleet.arrays.envelope.active(0)
    t, x, v, tilt = _step(fleet, gcs, rec, (50.0, 0.0, -ALT), 25.0)
    k = t > 10.0
    assert tilt[k].max() <= 47.0 and np.hypot(v[k, 0], v[k, 1]).max() < 12.5
    assert np.linalg.norm(x[-1] - (50.0, 0.0, -ALT)) < 1.0


def test_param_set_of_mpc_xy_vel_max_takes_effect(make_fleet):
    fleet, gcs, _ = make_fleet(1, link="api", speed=4.0)
    rec = _airborne_in_offboard(fleet, gcs)
    _param_set(gcs, "MPC_XY_VEL_MAX", 4.0)
    assert fleet.vehicles[0].params["MPC_XY_VEL_MAX"] == 4.0
    t, x, v, tilt = _step(fleet, gcs, rec, (50.0, 0.0, -ALT), 12.0)
    hspeed = np.hypot(v[:, 0], v[:, 1])
    assert 4.0 * 0.9 <= hspeed.max() <= 4.0 * 1.15
    # a set the envelope cannot use is refused and the old value stays
    msg = mavlink.MAVLink_param_set_message(1, 1, b"MPC_THR_MIN", 0.999, mavlink.MAV_PARAM_TYPE_REAL32)
    _param_set(gcs, "MPC_THR_MAX", 0.9)
    gcs.send(1, msg)
    gcs.wait(lambda: any("MPC_THR_MIN" in s for s in gcs.statustext[1]), 5, "refusal of MPC_THR_MIN")
    assert abs(fleet.vehicles[0].params["MPC_THR_MIN"] - 0.12) < 1e-6
    assert abs(fleet.arrays.envelope.params.MPC_THR_MIN[0] - 0.12) < 1e-6


def _px4_hold_point(x: np.ndarray, v: np.ndarray, acc_hor: float = 3.0) -> np.ndarray:
    """PX4's Hold point in flight (Navigator's preproject_stop_point): ahead along the course over ground by
    v (v / 2 MPC_ACC_HOR + 0.6 s), at the current altitude."""
    speed = math.hypot(v[0], v[1])
    return np.array([x[0] + v[0] * (speed / (2 * acc_hor) + 0.6), x[1] + v[1] * (speed / (2 * acc_hor) + 0.6), x[2]])


def test_hold_point_is_px4s_preprojected_stop_point() -> None:
    af = load_airframe("x500")
    state = VehicleState.hovering(np.array([[1.0, 2.0, -10.0], [0.0, 0.0, -5.0]]), af.mass, af.gravity)
    state.v[0] = (3.0, -4.0, -2.0)  # 5 m/s horizontally, climbing
    arrays = FleetArrays(state, af)
    arrays.hold(0)
    arrays.hold(1)
    held = arrays.envelope.command.pos
    assert held[0] == pytest.approx(_px4_hold_point(state.x[0], state.v[0]), abs=1e-9)
    assert held[0, 0] - 1.0 == pytest.approx(3.0 * (5.0 / 6.0 + 0.6))  # 7.2 m ahead at 5 m/s, along the course
    assert held[1] == pytest.approx((0.0, 0.0, -5.0))  # at rest: here
    arrays.envelope.params.MPC_ACC_HOR[0] = 6.0
    arrays.hold(0)
    assert held[0] == pytest.approx(_px4_hold_point(state.x[0], state.v[0], 6.0), abs=1e-9)


def test_hold_in_flight_brakes_to_px4s_hold_point_and_stays(make_fleet):
    fleet, gcs, _ = make_fleet(1, link="api", speed=4.0)
    rec = _airborne_in_offboard(fleet, gcs)
    t0 = fleet.t
    gcs.stream(1, lambda: gcs.position_target(1, VEL_YAW_MASK, vel=(5.0, 0.0, 0.0)))
    gcs.wait(lambda: fleet.t >= t0 + 8.0, 60, "8 s at 5 m/s north")
    assert gcs.set_mode(1, 4, 3) == 0  # AUTO.LOITER (Hold), as MAVSDK's offboard.stop() / action.hold()
    t_hold = fleet.t
    gcs.stream(1, None)
    hold = fleet.arrays.envelope.command.pos[0].copy()
    t, x, v, _ = rec.since(t0)
    before = (t >= t_hold - t0 - 0.3) & (t <= t_hold - t0)
    assert min(np.linalg.norm(_px4_hold_point(a, b) - hold) for a, b in zip(x[before], v[before], strict=True)) < 0.1
    assert 4.0 < v[before][-1, 0] < 5.0  # the velocity loop against SIH's drag (docs/physics.md)
    gcs.wait(lambda: fleet.t >= t_hold + 15.0, 60, "15 s of Hold")
    t, x, v, _ = rec.since(t_hold)
    assert np.abs(x[:, 2] + ALT).max() < 0.3 and np.abs(x[:, 1]).max() < 0.1  # at its altitude, on its course
    # the velocity integral holding the drag at 4-5 m/s carries the vehicle past the point before it comes back
    assert 0.5 < x[:, 0].max() - hold[0] < 2.5
    assert np.linalg.norm(x[-1] - hold) < 0.5 and np.linalg.norm(v[-1]) < 0.1
