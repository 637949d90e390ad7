"""The world models without sockets: wind through drag, gusts, estimate noise, link faults, [world], options."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.mission import load_mission
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.adapters.config.world import DEFAULT_WIND_DRAG, NoisePreset, WorldSpec
from flycam_sitl.adapters.mavlink.link_faults import REORDER_HOLD_MS, FaultyPath, LinkFaults, LinkFaultSpec
from flycam_sitl.apps.sitl.estimate import EstimateNoise
from flycam_sitl.apps.sitl.world_cli import add_world_arguments, world_args, world_spec
from flycam_sitl.core.airframe import Airframe, LeeGains
from flycam_sitl.core.layout import Q_MODE, Q_THRUST
from flycam_sitl.core.setpoint import Mode, Setpoint
from flycam_sitl.core.sim import advance
from flycam_sitl.core.state import VehicleState
from flycam_sitl.core.wind import WindField, gust_step

ROOT = Path(__file__).resolve().parents[1]


def _hovering(b: int, drag: float) -> tuple[VehicleState, Setpoint, Airframe]:
    af = Airframe("drag", 2.0, ((0.02, 0.0, 0.0), (0.0, 0.02, 0.0), (0.0, 0.0, 0.04)), 0.2, 0.016, 12.0,
                  LeeGains(8.0, 5.0, 2.0, 0.3), motor_time_constant=0.0, linear_drag=drag)  # fmt: skip
    st = VehicleState.create(np.tile([0.0, 0.0, -10.0], (b, 1)))
    sp = Setpoint.zeros(b)
    sp.data[:, Q_MODE] = float(Mode.ATTITUDE)  # level (R_d = I), collective thrust = weight
    sp.data[:, Q_THRUST] = 2.0 * 9.81
    return st, sp, af


def test_wind_drags_a_level_hovering_vehicle_towards_the_air_velocity() -> None:
    """Level, thrust = weight: m dv/dt = -c (v - w), so v = w (1 - exp(-c t / m)) along the wind."""
    st, sp, af = _hovering(2, drag=1.0)
    wind = np.array([[3.0, 0.0, 0.0], [0.0, -2.0, 0.0]])
    out = advance(st, sp, af, 0.002, 1000, ground=False, wind=wind)  # 2 s
    expect = 1.0 - math.exp(-1.0 * 2.0 / 2.0)
    assert out.state.v[0, 0] == pytest.approx(3.0 * expect, rel=1e-3)
    assert out.state.v[1, 1] == pytest.approx(-2.0 * expect, rel=1e-3)
    assert abs(out.state.v[0, 1]) < 1e-6 and abs(out.state.v[1, 0]) < 1e-6


def test_no_wind_is_bit_identical_and_drag_acts_on_air_relative_velocity() -> None:
    st, sp, af = _hovering(3, drag=0.7)
    st.data[:, 3:6] = [[1.0, -2.0, 0.5], [0.0, 0.0, 0.0], [-3.0, 1.0, -0.25]]
    still = advance(st, sp, af, 0.002, 200, ground=False)
    zero = advance(st, sp, af, 0.002, 200, ground=False, wind=np.zeros((3, 3)))
    assert np.array_equal(still.state.data, zero.state.data)
    # moving with the air: no drag at all (the vehicle keeps its velocity exactly, as with c = 0)
    with_air = advance(st, sp, af, 0.002, 200, ground=False, wind=st.v.copy())
    st0, sp0, af0 = _hovering(3, drag=0.0)
    st0.data[:] = st.data
    assert np.allclose(with_air.state.v, advance(st0, sp0, af0, 0.002, 200, ground=False).state.v, atol=1e-12)
    with pytest.raises(ValueError, match="wind must be"):
        advance(st, sp, af, 0.002, 1, wind=np.zeros((2, 3)))


def test_gusts_have_their_sigma_and_correlation_time_and_follow_the_seed() -> None:
    b, dt, tau = 4000, 0.01, 2.0
    sigma = np.full(b, 1.5)
    g = np.random.default_rng(1).standard_normal((b, 3)) * [1.5, 1.5, 0.75]  # start stationary
    g0 = g.copy()
    rng = np.random.default_rng(2)
    for _ in range(int(tau / dt)):
        g = gust_step(g, sigma, np.full(b, tau), 0.5, dt, rng.standard_normal((b, 3)))
    assert np.std(g[:, :2]) == pytest.approx(1.5, rel=0.05)
    assert np.std(g[:, 2]) == pytest.approx(0.75, rel=0.05)
    corr = float(np.mean(g[:, 0] * g0[:, 0]) / 1.5**2)
    assert corr == pytest.approx(math.exp(-1.0), abs=0.05)  # correlation e^-1 after tau

    def field(seed: int) -> WindField:
        return WindField(np.tile([0.0, 3.0, 0.0], (2, 1)), np.ones(2), np.full(2, 2.0), np.random.default_rng(seed))

    a, same, other = field(7), field(7), field(8)
    for _ in range(50):
        wa, ws, wo = a.step(0.01).copy(), same.step(0.01).copy(), other.step(0.01).copy()
    assert np.array_equal(wa, ws) and not np.array_equal(wa, wo)
    assert not WindField(np.zeros((1, 3)), np.zeros(1), np.ones(1), np.random.default_rng()).active


def test_sih_noise_wanders_like_a_real_px4_sih_hover_and_leaves_the_truth_alone() -> None:
    """Real PX4 SIH (tests/data/reference/px4): estimate against truth RMS 0.12-0.19 m horizontally, 0.34-0.50 m
    vertically; relative altitude within about +-1 m; the reported vertical speed smooth as EKF2's (0.02 m/s from one
    20 Hz sample to the next) and saying how the reported position drifts; NONE vehicles exact."""
    n, dt = 40, 0.01
    noise = EstimateNoise([NoisePreset.SIH] * (n - 1) + [NoisePreset.NONE], np.random.default_rng(3))
    x = np.tile([0.0, 0.0, -7.0], (n, 1))
    v = np.zeros((n, 3))
    R = np.tile(np.eye(3), (n, 1, 1))  # noqa: N806
    alt, vz, hor = [], [], []
    for k in range(12_000):  # 120 s
        noise.step(dt)
        if k % 5 == 0:  # 20 Hz, as the recorded runs' LOCAL_POSITION_NED
            xr, vr, rr = noise.apply(x, v, R)
            alt.append(-xr[:, 2])
            vz.append(vr[:, 2])
            hor.append(xr[:, :2])
    alt_a, vz_a = np.array(alt), np.array(vz)
    hor_rms = float(np.sqrt(np.mean(np.sum(np.array(hor)[:, :-1] ** 2, axis=2))))
    assert 0.12 < hor_rms < 0.19
    assert np.array_equal(x, np.tile([0.0, 0.0, -7.0], (n, 1))) and not v.any()  # the truth is untouched
    assert np.all(alt_a[:, -1] == 7.0) and np.all(vz_a[:, -1] == 0.0)  # NONE: exactly the truth
    err = alt_a[:, :-1] - 7.0
    assert 0.34 < np.sqrt(np.mean(err**2)) < 0.50
    assert 0.9 < np.mean(np.abs(err) < 1.0) < 0.995  # +-1 m is about 2.4 sigma
    assert 0.04 < np.std(vz_a[:, :-1]) < 0.08  # real EKF2 on a level leg or a steady descent: 0.03-0.055 m/s
    assert np.std(np.diff(vz_a[:, :-1], axis=0)) < 0.02  # smooth: real EKF2 0.019-0.021 m/s per 20 Hz sample
    assert np.max(np.abs(vz_a)) < 0.4
    # the velocity error is the position error's (low-passed) rate of change: its integral over 2 s follows the
    # reported altitude's drift over the same 2 s (independent errors would give no correlation)
    drift = alt_a[40:, :-1] - alt_a[:-40, :-1]
    integral = np.cumsum(-vz_a[:, :-1], axis=0) * 0.05
    said = integral[40:] - integral[:-40]
    assert np.corrcoef(drift.ravel(), said.ravel())[0, 1] > 0.3
    att = np.degrees(np.abs(noise.att[:-1, :2]))
    assert att.max() < 3.0 and att.mean() > 0.05
    gps = noise.gps()
    assert gps is not None and gps[-1] == (3, 80, 120, 12) and all(g[0] == 3 and 8 <= g[3] <= 16 for g in gps)
    assert EstimateNoise([NoisePreset.NONE], np.random.default_rng()).gps() is None


def _run_path(spec: LinkFaultSpec, n: int, seed: int) -> tuple[list[int], FaultyPath[int]]:
    path: FaultyPath[int] = FaultyPath(spec, np.random.default_rng(seed))
    got: list[int] = []
    for i in range(n):
        t = i * 0.01
        got += [tag for _, tag in path.push(b"x", t, i)]
        got += [tag for _, tag in path.due(t)]
    got += [tag for _, tag in path.due(math.inf)]
    return got, path


def test_link_faults_loss_latency_duplication_reordering_in_numbers() -> None:
    got, path = _run_path(LinkFaultSpec(loss_pct=5.0), 20_000, 1)
    assert len(got) == 20_000 - path.stats.lost and 0.045 < path.stats.lost / 20_000 < 0.055
    assert got == sorted(got) and len(set(got)) == len(got)  # loss alone: order and uniqueness kept
    got, path = _run_path(LinkFaultSpec(duplicate_pct=10.0), 20_000, 2)
    assert 0.09 < path.stats.duplicated / 20_000 < 0.11 and len(got) == 20_000 + path.stats.duplicated
    assert sorted(set(got)) == list(range(20_000)) and got == sorted(got)
    got, path = _run_path(LinkFaultSpec(reorder_pct=10.0), 20_000, 2)
    assert 0.09 < path.stats.reordered / 20_000 < 0.11 and sorted(got) == list(range(20_000)) and got != sorted(got)
    where = {tag: k for k, tag in enumerate(got)}
    late = [where[i] - i for i in range(20_000)]
    assert max(late) == REORDER_HOLD_MS / 10  # held 30 ms: overtaken by the next 3 datagrams at 10 ms spacing
    # latency and jitter: nothing before the latency, everything within latency + jitter
    p: FaultyPath[int] = FaultyPath(LinkFaultSpec(latency_ms=50.0, jitter_ms=20.0), np.random.default_rng(3))
    assert p.push(b"a", 1.0, 0) == [] and p.due(1.049) == [] and [t for _, t in p.due(1.0701)] == [0]
    same, _ = _run_path(LinkFaultSpec(loss_pct=20.0, jitter_ms=30.0, duplicate_pct=5.0), 2000, 9)
    again, _ = _run_path(LinkFaultSpec(loss_pct=20.0, jitter_ms=30.0, duplicate_pct=5.0), 2000, 9)
    other, _ = _run_path(LinkFaultSpec(loss_pct=20.0, jitter_ms=30.0, duplicate_pct=5.0), 2000, 10)
    assert same == again and same != other
    with pytest.raises(ValueError, match="loss_pct"):
        LinkFaults(LinkFaultSpec(loss_pct=101.0), 0)
    assert not LinkFaultSpec().active and LinkFaultSpec(jitter_ms=1.0).active


def test_world_section_of_a_mission_and_its_errors(tmp_path: Path) -> None:
    m = load_mission(ROOT / "mission" / "world" / "fc6_straight_windy.toml")
    assert m.world.wind == (0.0, 3.0, 0.0) and m.world.gust_sigma == 1.0 and m.world.link.loss_pct == 5.0
    assert load_mission(ROOT / "mission" / "fc6_straight.toml").world == WorldSpec()
    text = (ROOT / "mission" / "fc6_straight.toml").read_text().replace("../vehicles", str(ROOT / "vehicles"))
    for body, field in (
        ('noise = "loud"', "world.noise"),
        ("link_loss_pct = 120.0", "world.link_loss_pct"),
        ("wind_mps = [1.0, 2.0]", "world.wind_mps"),
        ("gusts = 1.0", "world.gusts"),
    ):
        path = tmp_path / "m.toml"
        path.write_text(text + f"\n[world]\n{body}\n")
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            load_mission(path)
    assert WorldSpec().drag_for(0.0) == 0.0 and WorldSpec(wind=(1.0, 0, 0)).drag_for(0.0) == DEFAULT_WIND_DRAG
    assert WorldSpec(wind=(1.0, 0, 0)).drag_for(0.3) == 0.3 and WorldSpec(drag=0.2).drag_for(0.3) == 0.2


def test_sitl_world_options_parse_and_round_trip() -> None:
    p = argparse.ArgumentParser()
    add_world_arguments(p)
    spec = world_spec(p.parse_args(["--wind", "1,-2,0.5", "--gusts", "1", "--noise", "sih", "--link-loss", "5",
                                    "--link-latency", "20", "--link-jitter", "5", "--link-duplicate", "1",
                                    "--link-reorder", "2", "--drag", "0.5"]))  # fmt: skip
    assert spec.wind == (1.0, -2.0, 0.5) and spec.noise is NoisePreset.SIH and spec.drag == 0.5
    assert spec.link == LinkFaultSpec(5.0, 20.0, 5.0, 1.0, 2.0)
    assert world_spec(p.parse_args(world_args(spec))) == spec
    assert world_args(WorldSpec()) == [] and world_spec(p.parse_args([])) == WorldSpec()
    for bad in (["--noise", "loud"], ["--link-loss", "101"], ["--wind", "1,2"], ["--gusts", "-1"]):
        with pytest.raises(SystemExit):
            p.parse_args(bad)
