"""PX4's take-off profile (mc_pos_control Takeoff, navigator takeoff): spool-up and the climb-speed ramp keep the
vehicle on the ground for a few seconds after NAV_TAKEOFF; TAKEOFF ends NAV_MC_ALT_RAD below the altitude and Hold
finishes the climb; MPC_TKO_RAMP_T = COM_SPOOLUP_TIME = 0 lifts off at once."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

HOLD = 0x3040000
ALT = 5.0


def _param(gcs, s: int, name: bytes, value: float) -> None:  # type: ignore[no-untyped-def]
    gcs.send(s, mavlink.MAVLink_param_set_message(s, 1, name, value, mavlink.MAV_PARAM_TYPE_REAL32))


def test_takeoff_waits_on_the_ground_then_ends_below_its_altitude(make_fleet) -> None:
    fleet, gcs, _ = make_fleet(2, speed=2.0)
    for s in (1, 2):
        gcs.wait_heartbeat(s)
    _param(gcs, 2, b"MPC_TKO_RAMP_T", 0.0)
    _param(gcs, 2, b"COM_SPOOLUP_TIME", 0.0)
    vs = fleet.vehicles
    gcs.wait(lambda: vs[1].params["MPC_TKO_RAMP_T"] == 0.0 and vs[1].params["COM_SPOOLUP_TIME"] == 0.0, 5, "params")
    lift: dict[int, float] = {}  # sim s from NAV_TAKEOFF to 0.1 m up, seen by the fleet loop
    ended: dict[int, float] = {}  # altitude when TAKEOFF gave way to Hold
    sent: dict[int, float] = {}
    climbing: set[int] = set()  # seen in TAKEOFF

    def watch(t: float, f) -> None:  # type: ignore[no-untyped-def]
        for i in (0, 1):
            z = float(f.arrays.state.x[i, 2])
            if i in sent and i not in lift and z < -0.1:
                lift[i] = t - sent[i]
            if i in sent and vs[i].mode.name == "TAKEOFF":
                climbing.add(i)
            if i in climbing and i not in ended and vs[i].mode.name == "HOLD":
                ended[i] = -z

    fleet.add_observer(watch)
    for s in (1, 2):
        gcs.wait(lambda s=s: gcs.arm(s) == 0, 10, f"vehicle {s} armed")
        sent[s - 1] = vs[s - 1].clock()
        assert gcs.command(s, 22, math.nan, 0, 0, math.nan, math.nan, math.nan, vs[s - 1].home_alt + ALT) == 0
    for s in (1, 2):
        gcs.wait(lambda s=s: gcs.mode(s) == HOLD and abs(gcs.local(s)[2] + ALT) < 0.2, 40, f"vehicle {s} at 5 m")
    assert 2.5 < lift[0] < 5.5, lift  # spool-up (1 s) and most of the 3 s ramp on the ground (PX4 SIH: 3.5-4.6 s)
    assert lift[1] < 1.0, lift  # no spool-up, no ramp
    assert ALT - 0.8 <= ended[0] < ALT - 0.4, ended  # NAV_MC_ALT_RAD below, still climbing
    assert all(math.isfinite(v) for v in (*lift.values(), *ended.values()))
