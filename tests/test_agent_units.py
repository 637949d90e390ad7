"""Agent pieces without sockets: import isolation, the vehicle clock, sensing, origins."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from flycam_sitl.adapters.mavlink.client.clock import VehicleClock
from flycam_sitl.adapters.mavlink.client.flavour import LandedState, ModeKind
from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.apps.agent.agent import origin_from_home
from flycam_sitl.apps.agent.phases import (
    ExitCode,
    Outcome,
    TakeoffSignal,
    TakeoffWatch,
    Wait,
    takeoff_tolerance,
)
from flycam_sitl.apps.agent.sensing import relative_neighbours, target_at


def test_agent_and_target_do_not_import_the_simulator() -> None:
    code = (
        "import sys, flycam_sitl.apps.agent.agent, flycam_sitl.apps.agent.cli, flycam_sitl.apps.target as t\n"
        "import argparse; p = argparse.ArgumentParser(); t.add_arguments(p)\n"
        "bad = [m for m in sys.modules if m.startswith(('flycam_sitl.apps.sitl', 'flycam_sitl.core.sim',"
        " 'flycam_sitl.core.dynamics'))]\n"
        "print(bad); sys.exit(1 if bad else 0)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_vehicle_clock_follows_a_sped_up_vehicle_and_freezes_when_silent() -> None:
    c = VehicleClock(window_s=1.0, max_extrapolation_s=0.25)
    assert c.now(0.0) == 0.0 and not c.valid
    for k in range(100):  # vehicle at speed 2: 20 ms of vehicle time every 10 ms of wall time
        c.update(0.02 * k, 100.0 + 0.01 * k)
    assert math.isclose(c.rate, 2.0, rel_tol=1e-6)
    assert math.isclose(c.now(100.0 + 0.99 + 0.005), 0.02 * 99 + 0.01, rel_tol=1e-9)
    frozen = c.now(200.0)  # link silent: at most 0.25 s of wall extrapolation
    assert math.isclose(frozen, 0.02 * 99 + 2.0 * 0.25)
    assert c.now(100.0) >= frozen  # never runs backwards
    c.update(0.5, 101.49)  # vehicle restarted (boot time went back > 1 s) 0.5 s wall after its last stamp
    assert c.resets == 1
    # the clock goes on where the old boot would be (1.98 s + 2 x 0.5 s) instead of jumping back to 0.5 s
    assert math.isclose(c.now(101.49), 2.98, rel_tol=1e-9) and math.isclose(c.continued(0.5), 2.98, rel_tol=1e-9)
    assert math.isclose(c.to_boot(3.0), 0.52, rel_tol=1e-9)


def test_relative_neighbours_range_noise_and_extrapolation() -> None:
    me = np.array([0.0, 0.0, -7.0])
    near = codec.AgentState(1, 9.9, np.array([3.0, 0.0, -7.0]), np.array([1.0, 0.0, 0.0]))
    far = codec.AgentState(2, 10.0, np.array([0.0, 9.0, -7.0]), np.zeros(3))
    nb = relative_neighbours(10.0, me, np.zeros(3), [near, far], 8.0, 0.0, np.random.default_rng(0))
    np.testing.assert_allclose(nb.rel_pos[0, 0, 0], [3.1, 0.0, 0.0])  # moved to our instant with its velocity
    np.testing.assert_allclose(nb.rel_vel[0, 0, 0], [1.0, 0.0, 0.0])
    assert nb.valid.tolist() == [[[True, False]]]  # 9 m > rho = 8 m
    noisy = relative_neighbours(10.0, me, np.zeros(3), [near] * 2000, 8.0, 0.1, np.random.default_rng(1))
    err = noisy.rel_pos[0, 0] - np.array([3.1, 0.0, 0.0])
    assert 0.09 < err.std() < 0.11 and abs(err.mean()) < 0.01


def test_target_extrapolation_is_exact_on_a_straight_line() -> None:
    s = codec.TargetState(t=5.0, x=np.array([10.0, 0, 0]), v=np.array([2.0, 0, 0]), a=np.zeros(3),
                          q=np.array([1.0, 0, 0, 0]), omega=np.zeros(3), size=np.ones(3), t0=0.0, flags=1)
    ts = target_at(s, 5.03)
    np.testing.assert_allclose(ts.x[0], [10.06, 0, 0])
    assert ts.yaw[0] == 0.0
    # a sample as old as it still counts (TargetWatch's max_lag_s, 1 s) is carried all the way, no further
    np.testing.assert_allclose(target_at(s, 6.0).x[0], [12.0, 0, 0])
    np.testing.assert_allclose(target_at(s, 7.0).x[0], [12.0, 0, 0])


def test_origin_from_home() -> None:
    geo = (47.397742, 8.545594, 488.0)
    lat = geo[0] + math.degrees(3.0 / 6378137.0)
    lon = geo[1] + math.degrees(-6.0 / (6378137.0 * math.cos(math.radians(geo[0]))))
    o = origin_from_home((lat, lon, 489.0), geo, np.zeros(3))
    np.testing.assert_allclose(o, [3.0, -6.0, -1.0], atol=1e-6)


# ------------------------------------------------------------------ take-off decision (issue 16)
def _noisy_hover(rng: np.random.Generator, n: int, alt: float) -> list[tuple[float, float]]:
    """(altitude, vz) of a real SIH hover: altitude wandering +-1 m around ``alt``, |vz| of 0.1-0.6 m/s."""
    out = []
    for k in range(n):
        z = alt + math.sin(0.7 * k) * 0.8 + rng.uniform(-0.2, 0.2)
        vz = rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.6)
        out.append((z, vz))
    return out


def test_takeoff_completes_when_px4_says_hold_under_estimate_noise() -> None:
    alt = 7.0
    rng = np.random.default_rng(16)
    w = TakeoffWatch(alt)
    # on the ground in Hold (PX4's disarmed default) right after NAV_TAKEOFF was accepted: not done
    for _ in range(5):
        assert w.update(ModeKind.HOLD, LandedState.ON_GROUND, rng.uniform(-0.1, 0.1)) is TakeoffSignal.NONE
    # climbing in Takeoff, with noise, even above the target altitude: not done while PX4 says Takeoff
    for z in np.r_[np.linspace(0.2, 6.5, 30), [7.4, 8.3]]:
        assert w.update(ModeKind.TAKEOFF, LandedState.TAKEOFF, float(z)) is TakeoffSignal.NONE
    # PX4: "Takeoff detected", Hold, with the estimate at 5.2 m of 7 m and vz 0.5 m/s
    z, vz = 5.2, 0.5
    assert not (z > alt - 0.3 and abs(vz) < 0.3)  # the old rule would have waited here (the stall of issue 16)
    assert w.update(ModeKind.HOLD, LandedState.IN_AIR, z) is TakeoffSignal.AUTOPILOT_MODE


def test_takeoff_from_landed_state_and_altitude_fallback() -> None:
    alt = 7.0
    rng = np.random.default_rng(3)
    w = TakeoffWatch(alt)
    assert w.update(ModeKind.OTHER, LandedState.TAKEOFF, 3.0) is TakeoffSignal.NONE
    assert w.update(ModeKind.OTHER, LandedState.IN_AIR, 4.0) is TakeoffSignal.LANDED_STATE
    # an autopilot without a take-off mode (ArduCopter stays in GUIDED): the altitude within the tolerance counts,
    # whatever the vertical speed; the whole noisy hover is inside the tolerance
    assert takeoff_tolerance(alt) == pytest.approx(2.1)
    for z, _vz in _noisy_hover(rng, 50, alt):
        assert TakeoffWatch(alt).update(ModeKind.OFFBOARD, LandedState.UNDEFINED, z) is TakeoffSignal.ALTITUDE
    w = TakeoffWatch(alt)
    assert w.update(ModeKind.OTHER, LandedState.UNDEFINED, alt - 2.2) is TakeoffSignal.NONE
    assert w.update(ModeKind.OTHER, LandedState.UNDEFINED, alt - 2.0) is TakeoffSignal.ALTITUDE


def test_named_waits_expire_with_their_outcome_and_last_values() -> None:
    wait = Wait("OFFBOARD in the heartbeat", 30.0, Outcome.GIVE_UP, ExitCode.OFFBOARD_REFUSED).start(100.0)
    assert not wait.expired(129.9) and wait.expired(130.0)
    msg = wait.message(2, 130.5, "alt=7.01 m mode=HOLD")
    assert "agent 2: waited 30.5 s (timeout 30 s) for OFFBOARD in the heartbeat" in msg
    assert "last seen: alt=7.01 m mode=HOLD" in msg and msg.endswith("outcome: give up (exit OFFBOARD_REFUSED)")
    assert int(ExitCode.LEFT_OFFBOARD) == 3 and int(ExitCode.TAKEOFF_FAILED) == 4
    assert int(ExitCode.OFFBOARD_REFUSED) == 5
    ready = Wait("the target to start", 30.0, Outcome.RETRY).start(0.0)
    assert ready.message(0, 31.0, "no fresh target sample").endswith("outcome: retry")
