"""The team clock (issue 23): UTC from SYSTEM_TIME fitted against each vehicle's boot clock (client/timebase.py,
client/clock.py), so vehicles whose boot clocks started apart stamp one instant alike."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_sitl.adapters.mavlink.client.clock import VehicleClock
from flycam_sitl.adapters.mavlink.client.timebase import TimeBase

UTC0 = 1.8e9  # UTC of sim t = 0


def _system_time(offset_s: float, rate: float, t_sim: float) -> tuple[float, float]:
    """SYSTEM_TIME of a vehicle booted ``offset_s`` before sim t = 0 with a boot clock of ``rate``: (time_boot_ms
    in s, truncated as PX4's; UTC s)."""
    boot_ms = math.floor((t_sim + offset_s) * rate * 1000.0)
    return boot_ms / 1000.0, UTC0 + t_sim


def test_fit_recovers_offset_and_drift_within_the_millisecond() -> None:
    tb = TimeBase()
    offset, ppm = 0.3734, 40.0
    for k in range(40):
        tb.add(*_system_time(offset, 1 + ppm * 1e-6, 2.0 + k))
    assert abs(tb.drift_ppm + ppm) < 2.0  # utc - boot shrinks as a fast boot clock gains on UTC
    for t_sim in (5.0, 20.0, 41.5):
        boot = (t_sim + offset) * (1 + ppm * 1e-6)
        assert -1e-3 < tb.to_utc(boot) - (UTC0 + t_sim) < 0.1e-3  # at most the truncated millisecond late
        assert abs(tb.to_boot(tb.to_utc(boot)) - boot) < 1e-6
    assert tb.residual_s < 1e-3


def test_samples_at_other_fractions_of_the_millisecond_tighten_the_offset() -> None:
    tb = TimeBase()
    rng = np.random.default_rng(1)
    for t_sim in np.sort(rng.uniform(1.0, 30.0, 30)):  # a real autopilot: SYSTEM_TIME at arbitrary microseconds
        tb.add(*_system_time(0.3734, 1.0, float(t_sim)))
    assert abs(tb.to_utc(10.3734) - (UTC0 + 10.0)) < 0.1e-3
    whole = TimeBase()
    for k in range(5):  # whole-millisecond stamps (a SITL frame grid, no fractional offset): exact
        whole.add(*_system_time(0.25, 1.0, 1.0 + k))
    assert whole.to_utc(5.25) == pytest.approx(UTC0 + 5.0, abs=1e-9)


def test_two_vehicles_agree_on_an_instant_their_boot_clocks_do_not() -> None:
    a, b = TimeBase(), TimeBase()
    for k in range(5):
        a.add(*_system_time(0.05, 1.0, 1.0 + k))
        b.add(*_system_time(0.47, 1.0, 1.0 + k))
    t_sim = 7.25
    boot_a, boot_b = t_sim + 0.05, t_sim + 0.47
    assert abs(boot_a - boot_b) > 0.4
    assert abs(a.to_utc(boot_a) - b.to_utc(boot_b)) < 1e-3


def test_no_utc_is_ignored_and_a_reboot_starts_a_new_fit() -> None:
    tb = TimeBase()
    assert not tb.add(3.0, 0.0) and not tb.valid  # ArduPilot without GPS time sends time_unix_usec = 0
    assert not tb.add(3.0, math.nan)
    tb.add(100.0, UTC0 + 100.0)
    tb.add(0.5, UTC0 + 101.0)  # boot time went back: rebooted
    assert tb.valid and abs(tb.to_utc(0.5) - (UTC0 + 101.0)) < 1e-9


def test_vehicle_clock_moves_to_the_team_clock_and_back_to_boot() -> None:
    c = VehicleClock()
    c.update(10.0, 100.0)
    assert c.continued(10.0) == pytest.approx(10.0)
    assert c.sync(10.0, UTC0 + 9.6)
    assert c.continued(10.0) == pytest.approx(UTC0 + 9.6, abs=1e-6)
    assert c.to_boot(c.continued(12.0)) == pytest.approx(12.0, abs=1e-6)
    assert c.now(100.0) == pytest.approx(UTC0 + 9.6, abs=1e-6)
    # a reboot: the clock continues on the old fit, then the new boot's SYSTEM_TIME takes over
    c.update(10.9, 100.9)
    c.update(0.2, 103.0)
    assert c.resets == 1 and not c.team.valid
    assert c.continued(0.2) == pytest.approx(UTC0 + 9.6 + 0.9 + 2.1, abs=0.05)
    assert c.sync(0.2, UTC0 + 12.7)
    assert c.continued(0.2) == pytest.approx(UTC0 + 12.7, abs=1e-6)


def test_float_resolution_of_utc_stamps_is_far_below_the_law() -> None:
    t = UTC0 + 1234.567
    assert np.spacing(t) < 1e-6  # 0.24 us at 1.8e9 s: the law's 1 mm at 2 m/s is 500 us


def test_the_sitl_truth_and_the_team_clock_map_by_one_rule() -> None:
    from flycam_sitl.adapters.mavlink.team_time import mission_time, sim_of, utc_of

    utc_start, t0_sim = 1798172156.0, 21.78
    t0 = utc_of(t0_sim, utc_start)  # the target's t0, published on the team clock
    assert sim_of(t0, utc_start) == pytest.approx(t0_sim, abs=1e-6)
    assert mission_time(t0_sim + 30.0, t0, utc_start) == pytest.approx(30.0, abs=1e-6)
