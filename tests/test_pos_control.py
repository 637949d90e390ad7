"""PX4's position-control envelope (core/pos_control.py) flown in-core: x500 airframe, 100 Hz stage, 500 Hz physics.

PX4's reference figures (shared/notes/reference-autopilots.md) are measured on SIH, whose body has a linear drag of
SIH_KDV = 1 N/(m/s) on SIH_MASS = 1 kg, i.e. 1/s: that drag is what caps the 50 m step at 9.5 m/s under a 45 deg
tilt. ``X500_SIH`` is our x500 with the same drag per kilogram; the plain x500 (no drag) is flown too, against
the limits only (docs/physics.md, "PX4 position-control envelope", gives both sets of figures).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.core.pos_control import (
    EnvelopeCommand,
    EnvelopeMemory,
    EnvelopeMode,
    pos_control,
    pos_control_inplace,
)
from flycam_sitl.core.pos_params import PARAM_NAMES, PX4_DEFAULTS, PosControlParams
from flycam_sitl.core.setpoint import Mode, Setpoint
from flycam_sitl.core.sim import advance_inplace
from flycam_sitl.core.state import VehicleState
from flycam_sitl.core.trajectory import (
    TRAJ_SIZE,
    change_time,
    max_speed_from_distance,
    smooth_step,
    stop_speed,
    synced_acc,
)

X500 = dataclasses.replace(load_airframe("x500"), linear_drag=0.0)  # x500.toml carries SIH's drag; this is without
X500_SIH = dataclasses.replace(X500, linear_drag=1.0 * X500.mass)  # SIH_KDV / SIH_MASS = 1/s
FRAME = 0.01  # stage period (100 Hz)
PHYS = 0.002  # physics period (500 Hz)
HOME = (0.0, 0.0, -10.0)


@dataclass
class Flight:
    t: np.ndarray  # (N,) s
    x: np.ndarray  # (N, B, 3)
    v: np.ndarray  # (N, B, 3)
    tilt: np.ndarray  # (N, B) deg
    traj: np.ndarray  # (N, B, 12) AUTO reference memory
    vel_sp: np.ndarray  # (N, B, 3) the envelope's limited velocity setpoint

    def dist(self, target: tuple[float, float, float], b: int = 0) -> np.ndarray:
        return np.linalg.norm(self.x[:, b] - np.asarray(target), axis=1)

    def first_within(self, target: tuple[float, float, float], r: float) -> float:
        inside = np.flatnonzero(self.dist(target) <= r)
        return float(self.t[inside[0]]) if inside.size else math.inf

    def peak_hspeed(self) -> float:
        return float(np.hypot(self.v[:, 0, 0], self.v[:, 0, 1]).max())


class Rig:
    """B vehicles hovering at HOME, the envelope in front of the Lee controller, flown frame by frame."""

    def __init__(self, airframe=X500_SIH, batch: int = 1, x0: tuple[float, float, float] = HOME, **params: float):
        x0a = np.tile(np.asarray(x0, dtype=float), (batch, 1))
        self.af = airframe.packed()
        self.state = VehicleState.hovering(x0a, airframe.mass, airframe.gravity)
        self.params = PosControlParams.for_airframe(airframe, batch, **params)
        self.cmd = EnvelopeCommand.create(batch)
        self.mem = EnvelopeMemory.create(batch)
        self.base = Setpoint.position(x0a)
        self.out = Setpoint.zeros(batch)

    def fly(self, seconds: float) -> Flight:
        p = self.params.packed()
        rec: list[tuple[np.ndarray, ...]] = []
        for _ in range(round(seconds / FRAME)):
            pos_control_inplace(self.state, self.cmd, self.base, p, self.mem, FRAME, self.out)
            advance_inplace(self.state, self.out, self.af, PHYS, round(FRAME / PHYS))
            tilt = np.degrees(np.arccos(np.clip(self.state.R[:, 2, 2], -1.0, 1.0)))
            rec.append((self.state.x.copy(), self.state.v.copy(), tilt, self.mem.trajectory.copy(),
                        self.mem.velocity_setpoint.copy()))
        t = FRAME * np.arange(1, len(rec) + 1)
        return Flight(t, *(np.stack([r[i] for r in rec]) for i in range(5)))


def test_offboard_50m_position_step_then_descent_stays_in_px4s_envelope() -> None:
    rig = Rig()
    target = (50.0, 0.0, -10.0)
    rig.cmd.set_offboard(0, pos=target)
    f = rig.fly(15.0)
    assert 9.55 * 0.85 <= f.peak_hspeed() <= 9.55 * 1.15  # PX4: 9.5-9.6 m/s
    assert f.tilt.max() <= 46.0  # MPC_TILTMAX_AIR 45 deg
    assert np.abs(f.x[:, 0, 2] + 10.0).max() < 2.0
    assert 5.0 <= f.first_within(target, 1.0) <= 9.0  # PX4: within 1 m after 7 s
    assert f.x[:, 0, 0].max() - 50.0 < 2.5  # PX4: 1.9-2.0 m
    assert f.dist(target)[-1] < 0.5
    low = (50.0, 0.0, -2.0)
    rig.cmd.set_offboard(0, pos=low)
    g = rig.fly(10.0)
    assert 1.3 <= g.v[:, 0, 2].max() <= 1.55  # MPC_Z_VEL_MAX_DN 1.5
    assert g.dist(low)[-1] < 0.2


def test_offboard_10m_step_matches_px4s_timing() -> None:
    rig = Rig()
    target = (10.0, 0.0, -10.0)
    rig.cmd.set_offboard(0, pos=target)
    f = rig.fly(8.0)
    for r, px4 in ((2.0, 2.5), (1.0, 3.0), (0.5, 3.4)):
        assert px4 * 0.75 <= f.first_within(target, r) <= px4 * 1.25, r
    over = f.x[:, 0, 0].max() - 10.0
    assert 0.2 < over < 1.2  # PX4: 0.7 m
    assert 5.1 * 0.85 <= f.peak_hspeed() <= 5.1 * 1.15
    assert f.tilt.max() <= 46.0


def test_plain_x500_without_drag_keeps_the_limits() -> None:
    rig = Rig(X500)
    target = (50.0, 0.0, -10.0)
    rig.cmd.set_offboard(0, pos=target)
    f = rig.fly(15.0)
    assert 12.0 <= f.peak_hspeed() <= 12.0 * 1.1  # the setpoint is limited, the speed overshoots a little
    assert f.tilt.max() <= 46.0
    assert np.abs(f.x[:, 0, 2] + 10.0).max() < 0.5
    assert f.x[:, 0, 0].max() - 50.0 < 2.5
    assert f.dist(target)[-1] < 0.5
    rig.cmd.set_offboard(0, pos=(50.0, 0.0, -2.0))
    g = rig.fly(10.0)
    assert g.v[:, 0, 2].max() <= 1.5 * 1.1


def test_velocity_setpoints_beyond_the_limits_are_clamped() -> None:
    rig = Rig(X500, batch=3, x0=(0.0, 0.0, -30.0))
    rig.cmd.set_offboard(0, vel=(20.0, 0.0, 0.0), pos=(None, None, -30.0))
    rig.cmd.set_offboard(1, vel=(0.0, 0.0, 5.0), pos=(0.0, 0.0, None))
    rig.cmd.set_offboard(2, vel=(0.0, -9.0, -10.0), pos=(0.0, None, None))
    f = rig.fly(15.0)
    sp = f.vel_sp[-1]
    assert sp[0] == pytest.approx((12.0, 0.0, 0.0), abs=0.01)  # MPC_XY_VEL_MAX
    assert sp[1] == pytest.approx((0.0, 0.0, 1.5), abs=1e-12)  # MPC_Z_VEL_MAX_DN
    assert sp[2] == pytest.approx((0.0, -9.0, -3.0), abs=1e-12)  # within the limit: kept; MPC_Z_VEL_MAX_UP
    assert np.abs(f.v[-1] - sp).max() < 0.1  # the vehicle flies them
    # the limits are on the setpoint (as PX4): without drag the PI velocity loop overshoots them by < 10 %
    assert f.v[:, 0, 0].max() < 12.0 * 1.1 and f.v[:, 1, 2].max() < 1.5 * 1.1
    assert f.tilt.max() <= 46.0


def test_auto_goto_is_jerk_limited_at_cruise_speed() -> None:
    rig = Rig(X500)
    target = (40.0, 30.0, -10.0)
    rig.cmd.set_auto(0, target)
    f = rig.fly(20.0)
    ref_v, ref_a = f.traj[:, 0, 3:6], f.traj[:, 0, 6:9]
    assert np.linalg.norm(ref_v, axis=1).max() == pytest.approx(5.0, abs=0.05)  # MPC_XY_CRUISE
    assert np.linalg.norm(ref_a[:, :2], axis=1).max() <= 3.0 + 1e-9  # MPC_ACC_HOR
    jerk = np.linalg.norm(np.diff(ref_a, axis=0), axis=1) / FRAME
    assert jerk.max() <= 4.0 * 1.001  # MPC_JERK_AUTO
    assert f.peak_hspeed() < 5.0 * 1.06
    d = f.dist(target)
    assert d[-1] < 0.2
    overshoot = np.dot(f.x[:, 0, :2] - np.asarray(target[:2]), np.array([0.8, 0.6])).max()
    assert overshoot < 0.5
    assert 11.0 < f.first_within(target, 0.5) < 15.0  # 50 m at 5 m/s plus the ramps


def test_auto_climb_and_descent_use_the_auto_vertical_speeds() -> None:
    rig = Rig(X500, batch=2)
    rig.cmd.set_auto(0, (0.0, 0.0, -30.0))
    rig.cmd.set_auto(1, (0.0, 0.0, -2.0), speed_dn=0.7)  # MPC_LAND_SPEED-like override
    f = rig.fly(14.0)
    assert f.v[:, 0, 2].min() == pytest.approx(-3.0, abs=0.1)  # MPC_Z_V_AUTO_UP
    assert f.v[:, 1, 2].max() == pytest.approx(0.7, abs=0.05)
    assert f.dist((0.0, 0.0, -30.0))[-1] < 0.3
    assert np.abs(f.traj[:, 0, 8]).max() <= 4.0 + 1e-9  # MPC_ACC_UP_MAX


def test_off_flag_passes_the_base_setpoint_through_exactly() -> None:
    rng = np.random.default_rng(7)
    rig = Rig(X500, batch=4)
    rig.base = Setpoint(rng.normal(size=rig.base.data.shape))
    rig.cmd.set_offboard(1, pos=(5.0, 0.0, -10.0))
    out, mem = pos_control(rig.state, rig.cmd, rig.base, rig.params, rig.mem, FRAME)
    off = [0, 2, 3]
    assert np.array_equal(out.data[off], rig.base.data[off])
    assert out.mode[1] == Mode.POSITION and not np.array_equal(out.data[1], rig.base.data[1])
    assert np.array_equal(out.b1_d[1], rig.base.b1_d[1])  # heading always from the base
    assert np.all(rig.mem.data == 0.0)  # pure form: the caller's memory is untouched
    assert mem.data[1].any() and not mem.data[off].any()


def test_non_finite_inputs_never_give_non_finite_outputs() -> None:
    rig = Rig(X500, batch=4)
    for b in range(4):
        rig.cmd.set_offboard(b, pos=(3.0, 0.0, -10.0))
    rig.fly(1.0)
    rig.cmd.pos[0] = (math.nan, math.inf, -math.inf)  # keep the last valid position setpoint
    rig.cmd.vel[1] = math.nan
    rig.cmd.vel_used[1] = 1.0
    rig.cmd.acc[2] = (math.inf, 0.0, math.nan)
    rig.cmd.mode[3] = math.nan  # keeps the last mode
    f = rig.fly(6.0)
    assert np.all(np.isfinite(rig.out.data))
    for b in range(4):
        assert f.dist((3.0, 0.0, -10.0), b)[-1] < 0.1
    bad = rig.params.packed()
    bad[1, :] = math.nan  # unchecked packed parameters: hold where it is
    rig.cmd.set_offboard(1, pos=(9.0, 0.0, -10.0))
    for _ in range(200):
        pos_control_inplace(rig.state, rig.cmd, rig.base, bad, rig.mem, FRAME, rig.out)
        advance_inplace(rig.state, rig.out, rig.af, PHYS, 5)
    assert np.all(np.isfinite(rig.out.data)) and np.all(np.isfinite(rig.mem.data))
    assert np.linalg.norm(rig.state.x[1] - (3.0, 0.0, -10.0)) < 0.1
    rig.state.data[2, 0:3] = math.nan  # a broken vehicle state: hold, finite
    pos_control_inplace(rig.state, rig.cmd, rig.base, rig.params, rig.mem, FRAME, rig.out)
    assert np.all(np.isfinite(rig.out.data))
    assert np.allclose(rig.out.x_d[2], (3.0, 0.0, -10.0), atol=0.1) and not rig.out.v_d[2].any()


def test_a_batch_reproduces_single_vehicles_bit_for_bit() -> None:
    cmds = [((20.0, 0.0, -10.0), EnvelopeMode.OFFBOARD), ((-5.0, 8.0, -4.0), EnvelopeMode.AUTO)]
    rig = Rig(X500, batch=2)
    for b, (tgt, mode) in enumerate(cmds):
        (rig.cmd.set_auto(b, tgt) if mode == EnvelopeMode.AUTO else rig.cmd.set_offboard(b, pos=tgt))
    both = rig.fly(3.0)
    for b, (tgt, mode) in enumerate(cmds):
        one = Rig(X500)
        (one.cmd.set_auto(0, tgt) if mode == EnvelopeMode.AUTO else one.cmd.set_offboard(0, pos=tgt))
        assert np.array_equal(one.fly(3.0).x[:, 0], both.x[:, b])


def test_parameters_have_px4_names_defaults_and_checks() -> None:
    p = PosControlParams.defaults(3, MPC_XY_CRUISE=8.0)
    assert p.batch == 3 and p.MPC_XY_CRUISE.tolist() == [8.0] * 3
    assert PX4_DEFAULTS["MPC_XY_VEL_MAX"] == 12.0 and PX4_DEFAULTS["MPC_TILTMAX_AIR"] == 45.0
    assert PX4_DEFAULTS["MPC_Z_VEL_MAX_DN"] == 1.5 and PX4_DEFAULTS["MPC_JERK_AUTO"] == 4.0
    assert p.packed().shape == (3, len(PARAM_NAMES))
    assert PosControlParams.for_airframe(X500, 1).MPC_THR_HOVER[0] == pytest.approx(1.0 / X500.thrust_to_weight)
    with pytest.raises(ValueError, match="MPC_XY_VEL_MAX"):
        PosControlParams.defaults(1, MPC_XY_VEL_MAX=-1.0)
    with pytest.raises(ValueError, match="unknown"):
        PosControlParams.defaults(1, MPC_NOPE=1.0)
    rig = Rig(X500)
    with pytest.raises(ValueError, match="dt"):
        pos_control_inplace(rig.state, rig.cmd, rig.base, rig.params, rig.mem, math.nan, rig.out)


@pytest.mark.parametrize("dist", [0.05, 0.5, 1.69, 5.0, 40.0])
def test_stop_speed_stops_exactly_within_the_distance(dist: float) -> None:
    jerk, acc = 4.0, 3.0
    v = stop_speed(jerk, acc, dist)
    t = acc / jerk
    covered = v ** 1.5 / math.sqrt(jerk) if v <= acc * t else v * v / (2 * acc) + v * t / 2
    assert covered == pytest.approx(dist, rel=1e-9)


@pytest.mark.parametrize(("jerk", "acc", "dist", "final"), [(4.0, 4.0, 5.7, 0.0), (4.0, 0.5, 2.0, 0.0),
                                                         (4.0, 3.0, 0.2, 0.0), (4.0, 4.0, 3.0, 1.0)])
def test_px4_vertical_braking_speed_solves_its_equation(jerk: float, acc: float, dist: float, final: float) -> None:
    """computeMaxSpeedFromDistance: v^2 = final^2 + 2 acc (dist - 2 v acc / jerk); near the point v ~ jerk d / 2 acc."""
    v = max_speed_from_distance(jerk, acc, dist, final)
    assert v * v == pytest.approx(final * final + 2.0 * acc * (dist - 2.0 * v * acc / jerk), rel=1e-9)
    assert max_speed_from_distance(jerk, acc, 1e-6) == pytest.approx(jerk * 1e-6 / (2.0 * acc), rel=1e-3)
    assert max_speed_from_distance(jerk, acc, 0.0, final) == final  # never below the speed to pass at
    assert max_speed_from_distance(jerk, acc, dist) < stop_speed(jerk, acc, dist)  # PX4's is the conservative one


def test_auto_climb_brakes_on_px4s_vertical_curve() -> None:
    """A 20 m AUTO climb: the reference's climb rate on its last metres follows computeMaxSpeedFromDistance with
    MPC_JERK_AUTO and MPC_ACC_UP_MAX (an approach at jerk / 2 acc = 0.5 /s), not a hard stop."""
    rig = Rig(X500)
    rig.cmd.set_auto(0, (0.0, 0.0, -30.0))
    f = rig.fly(16.0)
    ref_z, ref_vz = f.traj[:, 0, 2], -f.traj[:, 0, 5]
    left = ref_z - (-30.0)  # m still to climb
    tail = (left > 0.3) & (left < 5.0)
    curve = np.array([max_speed_from_distance(4.0, 4.0, d) for d in left[tail]])
    assert tail.sum() > 100
    assert np.all(ref_vz[tail] <= curve + 0.05) and np.all(ref_vz[tail] >= 0.8 * curve)
    t_tail = f.t[tail]
    assert t_tail[-1] - t_tail[0] > 4.0  # ~ln(5 / 0.3) / 0.5 s plus the faster start: an exponential-like tail
    assert f.dist((0.0, 0.0, -30.0))[-1] < 0.3


@pytest.mark.parametrize(("a0", "gap"), [(0.0, 0.3), (0.0, 5.0), (1.0, 2.0), (-1.0, 0.5), (0.0, 20.0)])
def test_velocity_change_time_and_its_stretched_profile(a0: float, gap: float) -> None:
    """VelocitySmoothing's durations (jerk 4, acc 3): the shortest change integrates to the gap; a change stretched
    to a longer total time has the lower peak acceleration whose ramp-constant-ramp profile covers the same gap."""
    jerk, acc = 4.0, 3.0
    t = change_time(a0, gap, jerk, acc)
    dt = 1e-4  # integrate the bang-bang profile: ramp toward the peak, hold, ramp down to zero at t
    peak = min(math.sqrt(0.5 * (2.0 * jerk * gap + a0 * a0)), acc)
    a, v, tt = a0, 0.0, 0.0
    while tt < t - 1e-9:
        down = t - tt <= a / jerk + 1e-12
        a = max(a - jerk * dt, 0.0) if down else min(a + jerk * dt, peak)
        v += a * dt
        tt += dt
    assert v == pytest.approx(gap, rel=0.01, abs=2e-3)
    for total in (1.5 * t + 0.1, 3.0 * t + 1.0):
        p = synced_acc(gap, total, jerk)
        assert p * (total - p / jerk) == pytest.approx(gap, rel=1e-9)
        assert 0.0 < p < max(peak, 1e-9) or gap == 0.0
    assert synced_acc(gap, change_time(0.0, gap, jerk, 1e9), jerk) == pytest.approx(math.sqrt(jerk * gap), rel=1e-6)


def test_a_climb_turning_level_keeps_climbing_while_the_horizontal_speed_builds_up() -> None:
    """PositionSmoothing's time synchronisation: a reference climbing at 0.4 m/s, 0.5 m below a new target 50 m
    away at its altitude, slows its climb over the ~2 s the horizontal needs to build up its speed (gaining ~0.5 m), not
    within the fraction of a second its own velocity change would take."""
    tr = np.zeros(TRAJ_SIZE)
    tr[2], tr[5], tr[11] = -29.5, -0.4, -0.4
    lim = (5.0, 3.0, 1.5, 3.0, 4.0, 3.0, 4.0)
    dt, vz, t = 0.01, [], 0.0
    z_start = tr[2]
    while t < 4.0:
        smooth_step(tr, (50.0, 0.0, -30.0), lim, dt)
        vz.append(-tr[5])
        t += dt
    vz_arr = np.array(vz)
    slow = float(np.flatnonzero(vz_arr < 0.1)[0]) * dt  # the climb rate falls below 0.1 m/s
    assert 1.5 < slow < 3.0
    assert z_start - tr[2] > 0.4  # altitude gained after the turn (without the synchronisation 0.27 m)
    assert math.hypot(tr[3], tr[4]) > 4.5


def test_takeoff_below_land_alt1_climbs_at_the_takeoff_acceleration() -> None:
    """PX4's FlightTaskAuto below MPC_LAND_ALT1 in a takeoff: vertical acceleration MPC_TKO_SPEED / MPC_TKO_RAMP_T
    (1.5 / 3 = 0.5 m/s^2, not MPC_ACC_UP_MAX) and the reference's altitude kept at the vehicle's; above that ceiling
    (or without one) the AUTO limits."""
    rig = Rig(X500, batch=3, x0=(0.0, 0.0, -1.0))
    ceilings = (-20.0, -6.0, math.nan)  # whole climb below / ceiling half-way / no takeoff limit
    for b, ceil in enumerate(ceilings):
        rig.cmd.set_auto(b, (0.0, 0.0, -11.0), speed_up=1.5, takeoff_ramp=3.0)
        rig.cmd.takeoff_ceiling[b] = ceil
        rig.mem.takeoff_progress[b] = 1.0  # in the air: no climb-speed ramp, the trajectory alone
    f = rig.fly(16.0)
    acc_up = -f.traj[:, :, 8]
    assert acc_up[:, 0].max() <= 0.5 + 1e-9 and (-acc_up[:, 0]).max() <= 0.5 + 1e-9
    assert np.abs(f.traj[:, 0, 2] - f.x[:, 0, 2]).max() < 0.05  # the reference rides on the vehicle
    below = f.x[:-1, 1, 2] > -6.0 + 0.05
    assert np.abs(acc_up[1:][below, 1]).max() <= 0.5 + 1e-9 and np.abs(acc_up[:, 1]).max() > 0.6  # ends at -6 m
    assert acc_up[:, 2].max() > 1.0
    fast = [float(f.t[np.flatnonzero(-f.v[:, b, 2] >= 1.4)[0]]) for b in range(3)]
    assert fast[0] > fast[2] + 1.5  # 1.4 m/s after ~3 s at 0.5 m/s^2, not ~1 s
    assert np.abs(f.v[:, :, 2]).max() < 1.5 * 1.1  # MPC_TKO_SPEED


def test_the_fleet_setpoint_can_be_both_base_and_output() -> None:
    rigs = [Rig(X500, batch=2), Rig(X500, batch=2)]
    for rig in rigs:
        rig.cmd.set_offboard(0, pos=(8.0, 0.0, -10.0))
        rig.base = Setpoint.position(rig.state.x.copy(), v_d=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
                                     propagate=True)  # vehicle 1 OFF: a ramp the physics propagates
    rigs[1].out = rigs[1].base
    separate, aliased = rigs[0].fly(2.0), rigs[1].fly(2.0)
    assert np.array_equal(separate.x[:, 0], aliased.x[:, 0])
    assert rigs[1].out.x_d[1, 0] == pytest.approx(2.0, abs=1e-9)  # the OFF ramp went on: 1 m/s for 2 s
    assert aliased.x[-1, 1, 0] > 1.5 and separate.x[-1, 1, 0] < 1.0  # a separate output restarts it each frame


def _px4_velocity_loop(v_sp: float, drag: float, seconds: float) -> np.ndarray:
    """PX4's horizontal velocity PID (MPC_XY_VEL_P/I/D_ACC defaults, derivative low-passed at MPC_VELD_LP, 100 Hz)
    on a point mass with linear drag ``drag`` (1/s) and no attitude lag: the speed at the end of each frame."""
    kp, ki, kd = PX4_DEFAULTS["MPC_XY_VEL_P_ACC"], PX4_DEFAULTS["MPC_XY_VEL_I_ACC"], PX4_DEFAULTS["MPC_XY_VEL_D_ACC"]
    k_lp = FRAME / (FRAME + 1.0 / (2.0 * math.pi * PX4_DEFAULTS["MPC_VELD_LP"]))
    v = v_prev = integral = v_dot = 0.0
    sub = 10
    out = []
    for _ in range(round(seconds / FRAME)):
        v_dot += k_lp * ((v - v_prev) / FRAME - v_dot)
        v_prev = v
        err = v_sp - v
        acc = kp * err + integral - kd * v_dot
        integral += ki * err * FRAME
        for _ in range(sub):
            v += (acc - drag * v) * FRAME / sub
        out.append(v)
    return np.array(out)


@pytest.mark.parametrize(("airframe", "drag"), [(X500_SIH, 1.0), (X500, 0.0)], ids=["sih-drag", "no-drag"])
@pytest.mark.parametrize("speed", [2.0, 5.0])
def test_velocity_steps_follow_px4s_velocity_pid_against_the_drag(airframe, drag: float, speed: float) -> None:
    """A velocity-only offboard step (MAVSDK's type_mask 2503) is PX4's PID on the velocity error, with no
    feed-forward and no acceleration limit (MPC_ACC_HOR is for AUTO and POSCTL): against SIH's drag of 1/s the
    proportional part settles at 1.8 / 2.8 of the setpoint at once and the integral (0.4/s^2) removes the rest with
    a 6.5 s time constant, as on PX4 SIH (docs/physics.md, "Velocity steps")."""
    rig = Rig(airframe, x0=(0.0, 0.0, -30.0))
    rig.cmd.set_offboard(0, vel=(speed, 0.0, 0.0))
    f = rig.fly(20.0)
    vx = f.v[:, 0, 0]
    model = _px4_velocity_loop(speed, drag, 20.0)
    late = f.t >= 1.0  # once the attitude loop (which the model has not) has caught up: the same loop
    assert np.abs(vx[late] - model[late]).max() < 0.04 * speed
    assert np.abs(f.v[:, 0, 1]).max() < 0.01 and np.abs(f.x[:, 0, 2] + 30.0).max() < 0.15  # z: zero velocity
    at = {s: float(vx[round(s / FRAME) - 1]) for s in (1.0, 1.5, 4.0, 20.0)}
    if drag:
        assert at[1.0] == pytest.approx(speed * 1.8 / 2.8, rel=0.05)  # the P part against the drag
        assert 0.80 * speed < at[4.0] < 0.86 * speed  # MAVSDK's 4 s legs: 1.6-1.7 of 2 m/s
        assert 0.94 * speed < at[20.0] < speed  # the integral gets there slowly and without overshoot
    else:
        assert at[1.5] == pytest.approx(speed, rel=0.05)  # no drag: there in 1.5 s...
        assert speed * 1.05 < vx.max() < speed * 1.12  # ...but the integral wound up meanwhile overshoots it
        assert at[20.0] == pytest.approx(speed, rel=0.02)


def _scurve_leg(rig: Rig, b: int, origin: tuple[float, float, float], target: tuple[float, float, float],
                time_constant: float, via: tuple[float, float, float] | None = None) -> np.ndarray:  # fmt: skip
    """Leg(s) as the ArduCopter personality commands them (apps/sitl/envelope.py does the same): WPNAV_* defaults,
    corner within WPNAV_RADIUS 2 m, 5 m/s^2 (2 WPNAV_ACCEL), WPNAV_ACCEL_Z 1 m/s^2."""
    from flycam_sitl.core import scurve as sc

    jerk, snap = sc.wpnav_jerk_snap(1.0, 0.15)
    lim = sc.Limits(10.0, 2.5, 1.5, 2.5, 1.0, float(jerk), float(snap))
    mid = target if via is None else via
    deltas = np.array([np.subtract(mid, origin), np.subtract(target, mid)])
    track = sc.track_limits(deltas, lim)
    profs = sc.plan(np.linalg.norm(deltas, axis=1), track)
    if via is None:
        profs[1] = 0.0
    speeds = np.asarray(track.speed_xy)
    rig.cmd.set_auto(b, target)
    rig.cmd.set_scurve(b, origin, mid, profs, time_constant, (2.0, 5.0, 1.0, float(speeds[0]), float(speeds[1])))
    rig.mem.start_scurve(b)
    return profs  # type: ignore[no-any-return]


def test_scurve_leg_puts_the_reference_on_arducopters_profile() -> None:
    """An AUTO command carrying an S-curve leg (core/scurve.py): without the time scaler the reference is the
    profile at the clock's time along the line, ends exactly on the target, and the vehicle follows it there."""
    from flycam_sitl.core import scurve as sc

    rig = Rig(X500_SIH, MPC_XY_VEL_MAX=12.0, MPC_XY_CRUISE=10.0)
    target = (40.0, 0.0, -10.0)
    prof = _scurve_leg(rig, 0, HOME, target, 0.0)[0]
    f = rig.fly(prof[sc.P_T_END] + 10.0)
    s, v, a, _ = sc.evaluate(np.repeat(prof[None, :], len(f.t), axis=0), f.t)
    assert f.traj[:, 0, 0] == pytest.approx(s, abs=1e-9)
    assert f.traj[:, 0, 3] == pytest.approx(v, abs=1e-9)
    assert f.traj[:, 0, 6] == pytest.approx(a, abs=1e-9)
    assert np.all(f.traj[:, 0, 1] == 0.0) and np.all(f.traj[:, 0, 2] == -10.0)
    assert np.array_equal(f.traj[-1, 0, :3], target)  # on the target: the envelope's "arrived"
    assert f.dist(target)[-1] < 0.5
    assert f.peak_hspeed() <= np.abs(v).max() * 1.05


def test_scurve_time_slows_while_the_vehicle_lags() -> None:
    """AC_WPNav's track scaler: a vehicle that cannot keep up (5 deg of tilt here) slows the leg's clock, not its
    speeds. A free vehicle runs at ~0.8 of the clock's rate here (PX4's loops with ArduCopter's gains lag the
    reference's start: the scaler asks for 95 % of its speed without lag); the held one falls far behind."""
    rig = Rig(X500_SIH, batch=2)
    rig.params.MPC_TILTMAX_AIR[1] = 5.0
    target = (40.0, 0.0, -10.0)
    for b in (0, 1):
        _scurve_leg(rig, b, HOME, target, 2.5)
    rig.fly(6.0)
    t_free, t_slow = rig.mem.scurve_time
    assert 4.5 <= t_free <= 6.0
    assert t_slow < 0.8 * t_free
    assert np.all(np.isfinite(rig.mem.data))


def test_scurve_fast_waypoint_blends_the_corner_as_ac_wpnav() -> None:
    """RTL's climb (5 m up) with the return (40 m) as its next leg: the return starts while the climb decelerates,
    once the blend's midpoint has left the climb's deceleration held at WPNAV_ACCEL_Z (the rest of the corner's limits
    hold earlier), so the climb's last seconds and the return's first overlap; the reference moves on smoothly and
    ends on the target."""
    from flycam_sitl.core import scurve as sc

    rig = Rig(X500_SIH)
    climb, home = (0.0, 0.0, -15.0), (-40.0, 0.0, -15.0)
    profs = _scurve_leg(rig, 0, HOME, home, 0.0, via=climb)
    f = rig.fly(profs[0, sc.P_T_END] + profs[1, sc.P_T_END] + 4.0)
    assert np.array_equal(f.traj[-1, 0, :3], home)
    moving = np.flatnonzero(f.traj[:, 0, 3] < -1e-9)  # the return's horizontal motion has begun
    start = f.t[moving[0]] - FRAME  # its first frame
    t_climb = profs[0, sc.P_T_END]
    # by hand: the deceleration (1 m/s^2) is held from T - 2 tj - t4 - tj ... until T - 2 tj - t2 (its last rise)
    p = profs[0]
    hold_end = t_climb - (2.0 * p[sc.P_TJ] + p[sc.P_T2])
    expected = 2.0 * hold_end - t_climb  # the midpoint t + (T - t) / 2 leaves the hold
    assert start == pytest.approx(expected, abs=FRAME + 1e-9), (start, expected)
    assert t_climb - start == pytest.approx(2.0 * (2.0 * p[sc.P_TJ] + p[sc.P_T2]), abs=FRAME + 1e-9)
    # the reference's velocity is continuous (no step larger than the accelerations allow in one frame)
    dv = np.abs(np.diff(f.traj[:, 0, 3:6], axis=0)).max()
    assert dv <= 2.6 * FRAME
    assert f.dist(home)[-1] < 0.5


def test_scurve_without_a_climb_starts_the_return_at_once() -> None:
    """Already at the return altitude: the climb leg is empty (no profile), so the return starts on the first frame,
    as AC_WPNav's finished zero-length leg hands over to its next."""
    from flycam_sitl.core import scurve as sc

    rig = Rig(X500_SIH)
    home = (-10.0, 0.0, -10.0)
    profs = _scurve_leg(rig, 0, HOME, home, 0.0, via=HOME)
    assert profs[0, sc.P_T_END] == 0.0 and profs[1, sc.P_T_END] > 0.0
    f = rig.fly(1.0)
    assert rig.mem.scurve_next_time[0] == pytest.approx(1.0)
    s, _, _, _ = sc.evaluate(profs[1][None, :], 1.0)
    assert f.traj[-1, 0, 0] == pytest.approx(HOME[0] - s[0])
