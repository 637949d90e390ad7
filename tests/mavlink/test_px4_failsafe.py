"""PX4 details on the wire: STATUSTEXT only to ground stations, the preflight window, the offboard-loss actions."""

from __future__ import annotations

import time

from sitl_gcs import MockGCS, fleet_ports

from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.personality.px4.failsafe import OffboardLossAction, loss_action


def test_loss_action_falls_back_to_return_without_rc() -> None:
    assert [loss_action(v) for v in range(8)] == [
        OffboardLossAction.RETURN, OffboardLossAction.RETURN, OffboardLossAction.RETURN, OffboardLossAction.RETURN,
        OffboardLossAction.LAND, OffboardLossAction.HOLD, OffboardLossAction.TERMINATE, OffboardLossAction.DISARM,
    ]  # fmt: skip
    assert loss_action(1, rc_available=True) is OffboardLossAction.ALTITUDE
    assert loss_action(42) is OffboardLossAction.RETURN


def test_statustext_only_where_a_gcs_heartbeat_is_heard_and_preflight_window() -> None:
    ports = fleet_ports(1)
    api = MockGCS(ports["base_port"], heartbeat=False)  # like an onboard script that never says what it is
    api.keep.add("SYS_STATUS")
    gcs = MockGCS(ports["gcs_port"])  # sends MAV_TYPE_GCS heartbeats
    try:
        with Fleet(FleetConfig(vehicles=1, **ports)) as fleet:
            first = api.wait(lambda: api.get(1, "HEARTBEAT"), 5, "first heartbeat")
            assert first.system_status == 0  # UNINIT: preflight checks not passed yet
            api.wait(lambda: api.get(1, "SYS_STATUS"), 5, "SYS_STATUS")
            first_status = api.messages[0]  # sent in the first 0.2 s of sim time (5 Hz)
            assert not first_status.onboard_control_sensors_health & 0x10000000  # PREARM_CHECK unhealthy: not armable
            assert api.arm(1) == 1 and not fleet.vehicles[0].armed  # TEMPORARILY_REJECTED in the window
            api.wait_heartbeat(1)  # system_status STANDBY after 1 s of sim time
            gcs.wait_heartbeat(1)
            api.wait(lambda: api.get(1, "SYS_STATUS").onboard_control_sensors_health & 0x10000000, 2, "armable")
            assert api.arm(1) == 0
            gcs.wait(lambda: any("Armed" in t for t in gcs.statustext[1]), 3, "STATUSTEXT on the GCS link")
            assert api.arm(1, arm=False) == 0
            time.sleep(0.3)
            assert api.statustext[1] == []  # the API link never heard a GCS: no STATUSTEXT at all
    finally:
        api.close()
        gcs.close()
