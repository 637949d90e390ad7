"""core/scurve.py: ArduPilot's S-curve leg (AP_Math SCurve for a straight segment) as a batched profile generator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_sitl.core import scurve as sc

JERK, SNAP = sc.wpnav_jerk_snap(1.0, 0.15)  # WPNAV_JERK 1 m/s^3, ATC_INPUT_TC 0.15 s: tj = 0.3 s
COPTER = sc.Limits(speed_xy=10.0, speed_up=2.5, speed_dn=1.5, accel_xy=2.5, accel_z=1.0, jerk=JERK, snap=SNAP)


def sample(profile: np.ndarray, n: int = 40001) -> tuple[np.ndarray, ...]:
    t = np.linspace(0.0, profile[sc.P_T_END], n)
    p, v, a, j = sc.evaluate(np.repeat(profile[None, :], n, axis=0), t)
    return t, p, v, a, j


def test_wpnav_snap_gives_arducopters_jerk_time() -> None:
    """AC_WPNav: snap = 0.5 jerk pi / (2 ATC_INPUT_TC); the raised-cosine jerk ramp then lasts jerk pi / (2 snap)."""
    assert float(JERK) == 1.0
    assert float(SNAP) == pytest.approx(0.5 * math.pi / 0.3)
    assert sc.plan(np.array([40.0]), COPTER)[0, sc.P_TJ] == pytest.approx(0.3)
    assert float(sc.wpnav_jerk_snap(1.0, 0.0)[1]) == pytest.approx(0.5 * math.pi / 0.2)  # input_tc at least 0.1 s


def test_long_leg_profile_times_by_hand() -> None:
    """200 m at 10 m/s, 2.5 m/s^2, 1 m/s^3: Am = 2.5 needs t2 = Am / Jm - tj = 2.2 s of held jerk; the acceleration
    rises and falls in c = 2 tj + t2 = 2.8 s each, the hold t4 = V / Am - c = 1.2 s; the acceleration phase (6.8 s)
    covers 10 x 6.8 / 2 = 34 m, so the cruise lasts (200 - 68) / 10 = 13.2 s: 26.8 s in all."""
    (prof,) = sc.plan(np.array([200.0]), COPTER)
    assert prof[[sc.P_JM, sc.P_TJ, sc.P_T2, sc.P_T4, sc.P_T6, sc.P_T15]] == pytest.approx([1.0, 0.3, 2.2, 1.2, 2.2,
                                                                                            13.2])  # fmt: skip
    assert prof[sc.P_T_END] == pytest.approx(26.8)
    _, p, v, _, _ = sample(prof)
    assert v.max() == pytest.approx(10.0, abs=1e-6)
    assert p[-1] == pytest.approx(200.0, abs=1e-9)


def test_rtl_return_of_40_m_peaks_below_wpnav_speed() -> None:
    """40 m: the acceleration phase must fit in 20 m. Without a hold it ends at Am (tj + Am / Jm) = 7 m/s after 5.6 s,
    19.6 m; the hold t4 solving 2.5 (2.8 + t4)(5.6 + t4) / 2 = 20 is (-8.4 + sqrt(2.8^2 + 64)) / 2 = 0.038 s, so the
    leg peaks at 2.5 (2.8 + t4) = 7.09 m/s with no cruise and lasts 2 (5.6 + t4) = 11.28 s."""
    (prof,) = sc.plan(np.array([40.0]), COPTER)
    t4 = 0.5 * (-8.4 + math.sqrt(2.8**2 + 64.0))
    assert prof[sc.P_T4] == pytest.approx(t4)
    assert prof[sc.P_T15] == pytest.approx(0.0, abs=1e-9)
    assert prof[sc.P_T_END] == pytest.approx(2.0 * (5.6 + t4))
    _, p, v, _, _ = sample(prof)
    assert v.max() == pytest.approx(2.5 * (2.8 + t4), abs=1e-6)
    assert p[-1] == pytest.approx(40.0, abs=1e-9)


def test_short_leg_shrinks_the_jerk_pulse_at_the_snap_limit() -> None:
    """5 cm: even one jerk pulse of 0.3 s is too much. tj and Jm shrink together (Jm = 2 snap tj / pi) until the
    acceleration phase of 4 tj covers half the leg: 8 snap tj^4 / pi = 0.025 m, so tj = (0.025 pi / (8 snap))^(1/4)
    and the leg lasts 8 tj."""
    (prof,) = sc.plan(np.array([0.05]), COPTER)
    tj = (0.025 * math.pi / (8.0 * float(SNAP))) ** 0.25
    assert prof[sc.P_TJ] == pytest.approx(tj)
    assert prof[sc.P_JM] == pytest.approx(2.0 * float(SNAP) * tj / math.pi)
    assert prof[[sc.P_T2, sc.P_T4, sc.P_T6, sc.P_T15]] == pytest.approx([0.0, 0.0, 0.0, 0.0], abs=1e-12)
    assert prof[sc.P_T_END] == pytest.approx(8.0 * tj)


def test_medium_leg_lowers_the_acceleration() -> None:
    """3 m at 2.5 m/s^2: the full acceleration's phase alone (19.6 m) overshoots 1.5 m, so Am is lowered (no hold):
    with u = tj + Am / Jm the phase covers Am u^2 = 1.5 m."""
    (prof,) = sc.plan(np.array([3.0]), COPTER)
    am = prof[sc.P_JM] * (prof[sc.P_TJ] + prof[sc.P_T2])
    u = prof[sc.P_TJ] + am / prof[sc.P_JM]
    assert am < 2.5 and prof[sc.P_T4] == pytest.approx(0.0, abs=1e-9)
    assert am * u * u == pytest.approx(1.5)


@pytest.mark.parametrize("length", [0.003, 0.05, 0.4, 1.0, 3.0, 7.0, 19.0, 40.0, 40.05, 75.0, 300.0])
@pytest.mark.parametrize("limits", [(10.0, 2.5, 1.0), (2.5, 1.0, 1.0), (5.0, 5.0, 20.0), (1.0, 0.5, 2.0)])
def test_limits_hold_and_the_leg_ends_at_rest(length: float, limits: tuple[float, float, float]) -> None:
    """Never faster, harder or jerkier than asked, the snap within its limit, moving forward only, and at the end
    of a finite time: the whole length, speed and acceleration zero."""
    speed, accel, jerk = limits
    snap = float(sc.wpnav_jerk_snap(jerk, 0.15)[1])
    lim = sc.Limits(speed, speed, speed, accel, accel, jerk, snap)
    (prof,) = sc.plan(np.array([length]), lim)
    assert 0.0 < prof[sc.P_T_END] < math.inf
    t, p, v, a, j = sample(prof)
    tol = 1e-9
    assert v.max() <= speed + tol and v.min() >= 0.0
    assert np.abs(a).max() <= accel + tol and np.abs(j).max() <= jerk + tol
    assert np.abs(np.diff(j) / np.diff(t)).max() <= snap * 1.001
    assert np.all(np.diff(p) >= -1e-12)
    assert p[-1] == pytest.approx(length, rel=1e-9, abs=1e-12)
    assert v[-1] == pytest.approx(0.0, abs=1e-9) and a[-1] == 0.0
    after = sc.evaluate(prof[None, :], prof[sc.P_T_END] + 5.0)  # held at the end
    assert after[0][0] == pytest.approx(length) and after[1][0] == pytest.approx(0.0, abs=1e-9)


def test_batched_legs_equal_one_by_one_and_empty_legs_are_zero() -> None:
    lengths = np.array([40.0, 0.0, 5.0, -1.0, np.nan, 0.05])
    profs = sc.plan(lengths, COPTER)
    assert profs.shape == (6, sc.PROFILE_SIZE)
    for i in (0, 2, 5):
        assert np.array_equal(profs[i], sc.plan(lengths[i : i + 1], COPTER)[0])
    assert not profs[[1, 3, 4]].any()
    p, v, a, j = sc.evaluate(profs, np.full(6, 3.0))
    assert p[1] == v[1] == a[1] == j[1] == 0.0
    assert sc.plan(np.array([10.0]), sc.Limits(0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0))[0, sc.P_T_END] == 0.0


def test_track_limits_combine_horizontal_and_vertical() -> None:
    """kinematic_limit: a climb at 45 deg is held to 2.5 / sin 45 by the climb speed, a shallow descent by the
    horizontal speed, a vertical leg by its vertical limit; the acceleration uses WPNAV_ACCEL_Z both ways."""
    d = np.array([[1.0, 0.0, -1.0], [0.0, 0.0, -5.0], [0.0, 0.0, 5.0], [40.0, 0.0, 0.0], [10.0, 0.0, 0.1], [0, 0, 0]])
    v = sc.kinematic_limit(d, 10.0, 2.5, 1.5)
    assert v[:4] == pytest.approx([2.5 * math.sqrt(2.0), 2.5, 1.5, 10.0])
    assert v[4] == pytest.approx(10.0 / (10.0 / math.hypot(10.0, 0.1)))
    assert v[5] == 0.0
    lim = sc.track_limits(d[:3], COPTER)
    assert np.asarray(lim.accel_xy) == pytest.approx([math.sqrt(2.0), 1.0, 1.0])
    climb = sc.plan_track(np.array([[0.0, 0.0, -5.0]]), COPTER)[0]
    _, p, v5, a5, _ = sample(climb)
    assert v5.max() <= 2.5 and np.abs(a5).max() <= 1.0 + 1e-9 and p[-1] == pytest.approx(5.0)
