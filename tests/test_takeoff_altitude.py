"""Take-off altitude that holds (issue 23 item 3), over real UDP against the SITL's PX4 personality: PX4's navigator
copies its parameters at most once per interval (personality/px4/navigator_params.py), so MIS_TAKEOFF_ALT set
right after another parameter is not what a NaN NAV_TAKEOFF climbs to; the agent's take-off (control.takeoff:
param7 = the altitude AMSL from the vehicle's HOME_POSITION) climbs to the altitude asked, and the altitude the
autopilot announces is read."""

from __future__ import annotations

import math
import random
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.config.world import WorldSpec
from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.flavour import ModeKind
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.ports import free_udp_block
from flycam_sitl.apps.agent.connect import wait_home
from flycam_sitl.apps.agent.phases import TakeoffWatch, check_announced
from flycam_sitl.apps.sitl import FleetConfig, FleetProcess

ASKED_M = 6.0
#: a navigator interval much longer than the few seconds the sequence takes even on a loaded machine (PX4's is 1 s:
#: the mechanism is the same, only the window is wider)
INTERVAL_S = 10.0


def _gcs_heartbeat(link: VehicleLink) -> None:
    """PX4 sends STATUSTEXT only where a ground station is: say we are one."""
    link.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)


def _arm(link: VehicleLink, deadline: float) -> None:
    while True:  # PX4 refuses arming in its preflight window
        try:
            control.arm(link)
            return
        except control.CommandFailed:
            if time.monotonic() > deadline:
                raise
            link.poll(0.2)


def _climb(link: VehicleLink, deadline: float) -> float:
    """Until the take-off ends in Hold: the altitude then (relative to home)."""
    seen = False
    while time.monotonic() < deadline:
        link.poll(0.05)
        _gcs_heartbeat(link)
        seen |= link.tm.mode is ModeKind.TAKEOFF
        if seen and link.tm.mode is ModeKind.HOLD:
            time.sleep(0.5)
            link.poll(0.0)
            return float(-link.tm.x[2])
    raise AssertionError(f"no Takeoff -> Hold within the deadline; last: mode {link.tm.mode_name}, "
                         f"alt {-link.tm.x[2]:.2f} m")  # fmt: skip


@pytest.mark.timeout(300)
def test_a_parameter_set_inside_the_navigator_interval_is_not_the_takeoff_altitude_param7_is() -> None:
    rng = random.Random()
    base, api_local = free_udp_block(2, rng), free_udp_block(2, rng)
    cfg = FleetConfig(vehicles=2, base_port=base, api_local_base=api_local, gcs_port=0,
                      world=WorldSpec(px4_param_interval_s=INTERVAL_S))  # fmt: skip
    with FleetProcess(cfg, ready_timeout=240.0), VehicleLink(f"udpin:127.0.0.1:{base}", 1) as nan_link, \
            VehicleLink(f"udpin:127.0.0.1:{base + 1}", 2) as amsl_link:  # fmt: skip
        deadline = time.monotonic() + 240.0
        for link in (amsl_link, nan_link):  # the NaN one last: its take-off follows its parameters at once
            link.wait_vehicle(60.0)
            _gcs_heartbeat(link)
            assert wait_home(link, 30.0)
            # what an agent does: its mission's [autopilot_params], then the take-off altitude
            control.set_param(link, "MPC_XY_P", 2.0)
            control.set_param(link, "MIS_TAKEOFF_ALT", ASKED_M)  # echoed by the parameter store at once
            assert link.params["MIS_TAKEOFF_ALT"] == pytest.approx(ASKED_M)
            _arm(link, deadline)
        # NaN altitude: PX4's navigator still has the MIS_TAKEOFF_ALT of before (2.5 m) and says so
        control.require(control.command(nan_link, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                                        math.nan, math.nan), "takeoff")  # fmt: skip
        nan_alt = _climb(nan_link, deadline)
        assert nan_link.tm.announced_takeoff_alt == pytest.approx(2.5)
        assert nan_alt == pytest.approx(2.5, abs=0.9)  # TAKEOFF hands over NAV_MC_ALT_RAD (0.8 m) below it
        watch = TakeoffWatch(ASKED_M)
        assert check_announced(0, nan_link.tm, ASKED_M, watch) is False  # the agent notices the mismatch
        # the agent's take-off: param7 = home AMSL + the altitude; no parameter read
        home_amsl = amsl_link.tm.home_lat_lon_alt[2] if amsl_link.tm.home_lat_lon_alt else math.nan
        assert amsl_link.tm.flavour.takeoff_command(ASKED_M, home_amsl)[6] == pytest.approx(home_amsl + ASKED_M)
        assert math.isnan(amsl_link.tm.flavour.takeoff_command(ASKED_M, None)[6])  # no home: NaN, the parameter
        _gcs_heartbeat(amsl_link)
        control.takeoff(amsl_link, ASKED_M)
        amsl_alt = _climb(amsl_link, deadline)
        assert amsl_alt == pytest.approx(ASKED_M, abs=0.9)  # TAKEOFF hands over NAV_MC_ALT_RAD (0.8 m) below it
        watch = TakeoffWatch(ASKED_M)
        assert check_announced(1, amsl_link.tm, ASKED_M, watch) is True  # "Takeoff to 6.0 m"
