"""PX4's RTL return altitude (the cone of rtl.cpp) and the AUTO landing slow-down, as pure functions."""

from __future__ import annotations

import math

import pytest

from flycam_sitl.apps.sitl.personality.px4.params import PX4_PARAMS
from flycam_sitl.apps.sitl.personality.px4.rtl import descent_speed, return_altitude

P = {s.name: float(s.default) for s in PX4_PARAMS} | {"MPC_Z_V_AUTO_DN": 1.5}


def test_px4_multicopter_defaults() -> None:
    assert (P["RTL_RETURN_ALT"], P["RTL_DESCEND_ALT"], P["RTL_LAND_DELAY"], P["RTL_CONE_ANG"]) == (30, 10, 0, 45)
    assert (P["RTL_MIN_DIST"], P["MPC_LAND_ALT1"], P["MPC_LAND_ALT2"], P["MPC_TKO_RAMP_T"]) == (10, 10, 5, 3)
    assert P["COM_SPOOLUP_TIME"] == 1.0


@pytest.mark.parametrize(
    ("distance", "altitude", "expected"),
    [
        (43.8, 10.0, 30.0),  # the recorded flight: beyond RTL_MIN_DIST, RTL_RETURN_ALT
        (8.0, 2.0, 8.0),  # within RTL_MIN_DIST: the 45 deg cone, 8 m
        (3.0, 1.0, 4.0),  # at least twice NAV_ACC_RAD outside the acceptance radius
        (1.5, 0.5, 3.0),  # inside NAV_ACC_RAD: twice the distance
        (0.5, 10.0, 10.0),  # near home and higher already: no climb, no descent first
        (100.0, 50.0, 50.0),  # above RTL_RETURN_ALT: keeps its altitude
    ],
)
def test_return_altitude_cone(distance: float, altitude: float, expected: float) -> None:
    assert return_altitude(distance, altitude, P) == pytest.approx(expected)


def test_return_altitude_without_cone_and_steeper_cone() -> None:
    assert return_altitude(1.0, 2.0, P | {"RTL_CONE_ANG": 0}) == 30.0
    assert return_altitude(8.0, 1.0, P | {"RTL_CONE_ANG": 30}) == pytest.approx(8.0 / math.tan(math.radians(30)))


def test_descent_speed_slows_near_the_ground() -> None:
    assert descent_speed(30.0, P) == 1.5 and descent_speed(10.0, P) == 1.5
    assert descent_speed(7.5, P) == pytest.approx(1.1) and descent_speed(5.0, P) == 0.7
    assert descent_speed(0.2, P) == 0.7 and descent_speed(-1.0, P) == 0.7
    assert descent_speed(3.0, P | {"MPC_LAND_ALT1": 2.0}) == 0.7  # a band upside down: the slow speed
