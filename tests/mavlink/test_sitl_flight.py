"""A pymavlink ground station flies simulated vehicles end to end over real UDP sockets."""

from __future__ import annotations

import math
import struct

import numpy as np
from proc_helpers import PATIENCE
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import POS_YAW_MASK, VEL_YAW_MASK

HOLD = 0x3040000
RTL = 0x5040000
OFFBOARD = 0x60000
LAND = 0x6040000
NAN7 = [math.nan] * 7


def struct_int(value: int) -> float:
    """An INT32 parameter value in PARAM_SET's float field, bytewise (as PX4 expects)."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def _dist(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return math.dist(a, b)


def test_three_vehicles_end_to_end_and_isolated(make_fleet):
    fleet, gcs, _ = make_fleet(3, speed=4.0)
    for s in (1, 2, 3):
        gcs.wait_heartbeat(s)
        assert gcs.get(s, "HEARTBEAT").autopilot == 12 and gcs.get(s, "HEARTBEAT").type == 2
        assert gcs.mode(s) == HOLD and not gcs.armed(s)
    flyers = (1, 2)
    targets = {1: (4.0, 0.0, -3.0), 2: (-3.0, 2.0, -4.0)}
    for s in flyers:
        assert gcs.arm(s) == 0
        assert gcs.command(s, 22, *NAN7) == 0  # NaN altitude -> MIS_TAKEOFF_ALT (2.5 m)
    for s in flyers:
        gcs.wait(lambda s=s: gcs.mode(s) == HOLD and abs(gcs.local(s)[2] + 2.5) < 0.15, 15, f"takeoff of {s}")
    # offboard position + yaw
    for s in flyers:
        tgt = targets[s]
        gcs.stream(s, lambda s=s, tgt=tgt: gcs.position_target(s, POS_YAW_MASK, tgt, yaw=0.5 * s))
    for s in flyers:
        gcs.wait(lambda s=s: gcs.offboard(s), 5, "offboard accepted")
    for s in flyers:
        gcs.wait(lambda s=s: _dist(gcs.local(s), targets[s]) < 0.2, 20, f"vehicle {s} at its target")
        gcs.wait(lambda s=s: abs(gcs.get(s, "ATTITUDE").yaw - 0.5 * s) < 0.05, 10, "yaw")
        assert gcs.mode(s) == OFFBOARD
    # offboard velocity: vehicle 1 flies east at 1 m/s, vehicle 2 north at 1 m/s
    vel = {1: (0.0, 1.0, 0.0), 2: (1.0, 0.0, 0.0)}
    for s in flyers:
        gcs.stream(s, lambda s=s: gcs.position_target(s, VEL_YAW_MASK, vel=vel[s], yaw=0.0))
    for s in flyers:
        gcs.wait(lambda s=s: gcs.get(s, "GLOBAL_POSITION_INT") and
                 np.allclose([gcs.get(s, "GLOBAL_POSITION_INT").vx, gcs.get(s, "GLOBAL_POSITION_INT").vy],
                             [100 * vel[s][0], 100 * vel[s][1]], atol=8), 10, f"velocity of {s}")  # fmt: skip
    gcs.wait(lambda: gcs.local(1)[1] > 1.0 and gcs.local(2)[0] > -2.0, 10, "1 m flown at velocity")
    # Hold: the vehicle stops and stays
    for s in flyers:
        assert gcs.set_mode(s, 4, 3) == 0
        gcs.stream(s, None)
    for s in flyers:
        gcs.wait(lambda s=s: gcs.mode(s) == HOLD, 5, "hold")
    held = {s: gcs.local(s) for s in flyers}
    gcs.wait(lambda: all(abs(gcs.get(s, "GLOBAL_POSITION_INT").vx) < 5 for s in flyers), 10, "stopped")
    held = {s: gcs.local(s) for s in flyers}
    # land and auto-disarm
    for s in flyers:
        assert gcs.command(s, 21, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
    for s in flyers:
        gcs.wait(lambda s=s: not gcs.armed(s), 30, f"auto-disarm of {s}")
        x = gcs.local(s)
        assert abs(x[2]) < 0.05 and _dist(x[:2], held[s][:2]) < 1.0
        assert gcs.get(s, "EXTENDED_SYS_STATE").landed_state == 1
    # isolation: vehicle 3 never moved nor armed, the flyers went to their own targets
    t, state = fleet.snapshot()
    assert np.isfinite(state.data).all()
    assert not gcs.armed(3) and _dist(gcs.local(3), (0, 0, 0)) < 1e-6
    assert "Armed by external command" not in gcs.statustext[3]
    x1, x2 = gcs.local(1), gcs.local(2)
    # reached (4, 0), then flew east (2), north (2): velocity-only setpoints hold no position, and the envelope's
    # velocity integrator, wound up against the x500's drag during the position step, drifts them sideways a little
    assert abs(x1[0] - 4.0) < 1.5 and x1[1] > 1.0
    assert x2[0] > -2.0 and abs(x2[1] - 2.0) < 1.5
    assert np.allclose(state.x[2], fleet.spawn[2], atol=1e-9)  # vehicle 3 at its spawn point (fleet frame)


def test_arm_refused_in_air_unless_forced_and_takeoff_needs_arming(make_fleet):
    fleet, gcs, _ = make_fleet(1, speed=2.0)
    gcs.wait_heartbeat(1)
    assert gcs.command(1, 22, *NAN7) == 1  # TEMPORARILY_REJECTED while disarmed
    assert gcs.arm(1) == 0
    assert gcs.command(1, 22, math.nan, 0, 0, math.nan, math.nan, math.nan, 488.0 + 3.0) == 0  # AMSL altitude
    gcs.wait(lambda: abs(gcs.local(1)[2] + 3.0) < 0.1 and gcs.mode(1) == HOLD, 15, "takeoff to 3 m")
    assert gcs.arm(1, arm=False) == 2  # DENIED: not landed
    assert gcs.armed(1)
    assert gcs.command(1, 12345) == 3  # UNSUPPORTED
    assert gcs.arm(1, arm=False, force=True) == 0  # forced: falls
    gcs.wait(lambda: abs(gcs.local(1)[2]) < 1e-3, 10, "fall to the ground")
    assert np.isfinite(fleet.snapshot()[1].data).all()


def test_offboard_needs_stream_and_loss_triggers_rtl(make_fleet):
    fleet, gcs, _ = make_fleet(1, link="api")
    gcs.wait_heartbeat(1)
    assert gcs.arm(1) == 0
    assert gcs.command(1, 22, *NAN7) == 0
    # the waits' timeouts (wall s) bound a hang only: what is asserted is in sim time
    gcs.wait(lambda: gcs.mode(1) == HOLD and gcs.local(1)[2] < -2.3, 60, "takeoff")
    assert gcs.set_mode(1, 6) == 0  # no setpoint stream: ACCEPTED (as PX4), but the mode stays Hold
    gcs.wait(lambda: any("Offboard is currently not available" in t for t in gcs.statustext[1]), 30, "text")
    assert gcs.mode(1) == HOLD
    gcs.stream(1, lambda: gcs.position_target(1, POS_YAW_MASK, (1.0, 1.0, -3.0)))
    gcs.wait(lambda: gcs.offboard(1), 30, "offboard")
    gcs.wait(lambda: _dist(gcs.local(1), (1, 1, -3)) < 0.2 and gcs.mode(1) == OFFBOARD, 60, "offboard target")
    v = fleet.vehicles[0]
    entered: list[float] = []  # sim time the vehicle entered RTL, recorded by the fleet loop itself
    fleet.add_observer(lambda t, f: entered.append(t) if not entered and v.mode.name == "RTL" else None)
    gcs.stream(1, None)
    # both: the GCS hears RTL in a HEARTBEAT the loop sent before it ran its observers for that frame
    gcs.wait(lambda: gcs.mode(1) == RTL and bool(entered), 60,
             "failsafe to RTL after COM_OF_LOSS_T (COM_OBL_RC_ACT 0, no RC)")  # fmt: skip
    assert 1.25 <= entered[0] - v.last_sp_sim <= 2.1  # sim s after the last setpoint: PX4 SIH's measured window
    assert any(t.startswith("Failsafe activated") for t in gcs.statustext[1])
    gcs.wait(lambda: any(t.startswith("RTL: start return") for t in gcs.statustext[1]), 30, "RTL text")
    assert gcs.get(1, "HEARTBEAT").system_status == 5  # CRITICAL after a failsafe
    assert gcs.armed(1) and v.failsafe


def test_offboard_loss_action_hold_and_land(make_fleet):
    fleet, gcs, _ = make_fleet(2, speed=2.0)
    for s, action in ((1, 5), (2, 4)):  # COM_OBL_RC_ACT 5 Hold, 4 Land
        gcs.wait_heartbeat(s)
        gcs.send(s, mavlink.MAVLink_param_set_message(s, 1, b"COM_OBL_RC_ACT", struct_int(action), 6))
        gcs.wait(lambda s=s, a=action: fleet.vehicles[s - 1].params["COM_OBL_RC_ACT"] == a, 3, "param")
        assert gcs.arm(s) == 0 and gcs.command(s, 22, *NAN7) == 0
    for s in (1, 2):
        gcs.wait(lambda s=s: gcs.mode(s) == HOLD and gcs.local(s)[2] < -2.3, 15, "takeoff")
        gcs.stream(s, lambda s=s: gcs.position_target(s, POS_YAW_MASK, (0.0, 0.0, -3.0)))
        gcs.wait(lambda s=s: gcs.offboard(s), 5, "offboard")
        gcs.stream(s, None)
    gcs.wait(lambda: gcs.mode(1) == HOLD and gcs.mode(2) == LAND, 5, "Hold and Land after the loss")
    assert gcs.get(1, "HEARTBEAT").system_status == 5
    gcs.wait(lambda: not gcs.armed(2), 30, "landed and disarmed")


def test_client_started_after_the_fleet_is_discovered():
    import time

    from sitl_gcs import MockGCS, fleet_ports

    from flycam_sitl.apps.sitl import Fleet, FleetConfig

    ports = fleet_ports(2)
    with Fleet(FleetConfig(vehicles=2, **ports)) as fleet:
        time.sleep(1.5)  # the vehicles send into closed ports (ICMP errors) meanwhile
        gcs = MockGCS(ports["base_port"] + 1)  # vehicle 2's API link
        try:
            hb = gcs.wait_heartbeat(2, timeout=3)
            assert hb.get_srcSystem() == 2 and gcs.get(1, "HEARTBEAT") is None
            assert gcs.arm(2) == 0 and fleet.vehicles[1].armed and not fleet.vehicles[0].armed
        finally:
            gcs.close()


def test_pymavlink_mavutil_script_from_an_ephemeral_port(make_fleet):
    """A stock pymavlink script (mavutil udpout) talks to a vehicle's API link; the link answers that address."""
    import time

    from pymavlink import mavutil

    fleet, gcs, ports = make_fleet(2, link="api")
    gcs.wait_heartbeat(1)
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports['api_local_base'] + 1}", source_system=255,
                                      dialect="common")  # fmt: skip
    try:
        deadline = time.monotonic() + PATIENCE * 10
        hb = None
        while hb is None and time.monotonic() < deadline:
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert hb is not None and hb.get_srcSystem() == 2
        conn.target_system, conn.target_component = 2, 1
        assert mavutil.mode_string_v10(hb) in ("AUTO.LOITER", "LOITER", "HOLD") or hb.custom_mode == HOLD
        conn.arducopter_arm()
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert ack is not None and ack.command == 400 and ack.result == 0
        assert fleet.vehicles[1].armed and not fleet.vehicles[0].armed
        assert len(fleet.links[1][0].remotes) == 1  # that script's ephemeral port; the default port has no client
    finally:
        conn.close()
