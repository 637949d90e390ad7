"""PX4's battery over MAVLink: SYS_STATUS / BATTERY_STATUS from the discharge model, SIM_BAT_* and the sitl options,
the BAT_* parameter checks, the COM_LOW_BAT_ACT failsafes, a reboot, the battery failure (docs/mavlink.md "Battery")."""

from __future__ import annotations

import argparse
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink
from sitl_gcs import MockGCS, fleet_ports

from flycam_sitl.adapters.mavlink.params import decode_value, encode_value
from flycam_sitl.adapters.mavlink.telemetry import LINK_API, LINK_GCS, STREAM_INDEX
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl import cli as sitl_cli

LOW, CRIT, EMERG = "Low battery level, return advised", "Critical battery level, land now", \
    "Emergency battery level, land immediately"  # fmt: skip
RTL, LAND = 0x05040000, 0x06040000


def _set(gcs: MockGCS, sysid: int, name: str, value: float, ptype: int) -> float:
    """PARAM_SET; the value the vehicle answers with."""
    gcs.params[sysid].pop(name, None)
    gcs.send(sysid, mavlink.MAVLink_param_set_message(sysid, 1, name.encode(), encode_value(value, ptype), ptype))
    pv = gcs.wait(lambda: gcs.params[sysid].get(name), 3, f"PARAM_VALUE {name}")
    return decode_value(pv.param_value, ptype)


def _takeoff(gcs: MockGCS, sysid: int) -> None:
    assert gcs.arm(sysid) == 0
    assert gcs.command(sysid, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0


def test_battery_failsafes_fire_once_per_level_with_each_com_low_bat_act():
    """Three vehicles 17 % full, a hover emptying a pack in 60 s: COM_LOW_BAT_ACT 0 warns, 2 lands at critical,
    3 returns at critical and lands at emergency; each level's text once. A fourth, armed already critical with
    COM_LOW_BAT_ACT 2, only warns at that level and lands at the next (PX4: the level at arming)."""
    ports = fleet_ports(4)
    gcs = MockGCS(ports["gcs_port"])
    cfg = FleetConfig(vehicles=4, speed=5.0, battery_start=17.0, battery_drain=60.0, **ports)
    real = mavlink.MAV_PARAM_TYPE_REAL32
    try:
        with Fleet(cfg) as fleet:
            for sysid, act in ((1, 0), (2, 2), (3, 3), (4, 2)):
                gcs.wait_heartbeat(sysid)
                assert _set(gcs, sysid, "COM_LOW_BAT_ACT", act, mavlink.MAV_PARAM_TYPE_INT32) == act
                if sysid == 4:
                    assert _set(gcs, 4, "SIM_BAT_START", 6.9, real) == pytest.approx(6.9)
                    assert _set(gcs, 4, "SIM_BAT_DRAIN", 200.0, real) == 200.0
                _takeoff(gcs, sysid)
            texts = gcs.statustext
            gcs.wait(lambda: all(EMERG in texts[s] for s in (1, 2, 3, 4)), 20, "emergency level on every vehicle")
            t_emerg = fleet.t
            gcs.wait(lambda: fleet.t - t_emerg >= 2.5, 5, "2.5 s of sim time more")  # nothing fires twice
            for s in (1, 2, 3):
                assert [texts[s].count(t) for t in (LOW, CRIT, EMERG)] == [1, 1, 1], texts[s]
                assert fleet.battery.remaining_pct(s - 1) < 5
            assert not any("Failsafe" in t for t in texts[1]) and gcs.mode(1) not in (RTL, LAND)
            assert [t for t in texts[2] if "Failsafe" in t] == ["Failsafe activated: critical battery level, land"]
            assert [t for t in texts[3] if "Failsafe" in t] == ["Failsafe activated: critical battery level, return",
                                                                "Failsafe activated: emergency battery level, land"]
            assert [texts[4].count(t) for t in (LOW, CRIT, EMERG)] == [0, 1, 1], texts[4]  # armed critical
            assert [t for t in texts[4] if "Failsafe" in t] == ["Failsafe activated: emergency battery level, land"]
            assert gcs.mode(2) == LAND and gcs.mode(3) == LAND and gcs.mode(4) == LAND
            assert fleet.vehicles[1].failsafe and fleet.vehicles[2].failsafe and not fleet.vehicles[0].failsafe
            bs = gcs.wait(lambda: gcs.get(1, "BATTERY_STATUS") if gcs.get(1, "BATTERY_STATUS").battery_remaining < 5
                          else None, 5, "BATTERY_STATUS at the emergency level")  # fmt: skip
            assert bs.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    finally:
        gcs.close()


def test_battery_telemetry_start_charge_params_reboot_and_failure():
    ports = fleet_ports(1)
    gcs = MockGCS(ports["gcs_port"])
    try:
        with Fleet(FleetConfig(vehicles=1, speed=4.0, battery_start=60.0, **ports)) as fleet:
            gcs.wait_heartbeat(1)
            ss = gcs.wait(lambda: gcs.get(1, "SYS_STATUS"), 5, "SYS_STATUS")
            assert ss.battery_remaining == 60 and ss.current_battery == 0  # disarmed: no current
            assert 14_800 < ss.voltage_battery < 15_800  # 4 cells at 60 % between 3.6 and 4.05 V
            assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            st = fleet.streams  # PX4's default rates: SYS_STATUS 5 / 1 Hz, BATTERY_STATUS 0.5 Hz on both links
            assert st.interval[0, LINK_API, STREAM_INDEX[mavlink.MAVLINK_MSG_ID_SYS_STATUS]] == pytest.approx(0.2)
            assert st.interval[0, LINK_GCS, STREAM_INDEX[mavlink.MAVLINK_MSG_ID_BATTERY_STATUS]] == pytest.approx(2.0)
            # bad values are refused with the value unchanged (ranges and PX4's orderings)
            real, i32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32
            assert _set(gcs, 1, "BAT_LOW_THR", 0.5, real) == pytest.approx(0.15)
            assert _set(gcs, 1, "BAT_EMERGEN_THR", 0.07, real) == pytest.approx(0.05)  # not below BAT_CRIT_THR
            assert _set(gcs, 1, "BAT1_V_EMPTY", 4.1, real) == pytest.approx(3.6)  # not below BAT1_V_CHARGED
            assert _set(gcs, 1, "COM_LOW_BAT_ACT", 4, i32) == 0
            assert _set(gcs, 1, "SIM_BAT_START", 120.0, real) == 60.0
            assert _set(gcs, 1, "SIM_BAT_DRAIN", -1.0, real) == 0.0
            # a new pack at 40 %, drained fast; six cells
            assert _set(gcs, 1, "SIM_BAT_START", 40.0, real) == 40.0
            assert _set(gcs, 1, "SIM_BAT_DRAIN", 200.0, real) == 200.0
            assert _set(gcs, 1, "BAT1_N_CELLS", 6, i32) == 6
            ss = gcs.wait(lambda: (lambda m: m if m.battery_remaining == 40 and m.voltage_battery > 22_000 else None)(
                gcs.get(1, "SYS_STATUS")), 3, "the new pack in SYS_STATUS")  # fmt: skip
            _takeoff(gcs, 1)
            hover = gcs.wait(lambda: (lambda m: m if m.current_battery > 1000 else None)(gcs.get(1, "SYS_STATUS")), 5,
                             "hover current")  # fmt: skip
            assert hover.voltage_battery < ss.voltage_battery  # sag under load
            gcs.wait(lambda: gcs.get(1, "SYS_STATUS").battery_remaining <= 35, 10, "discharge")
            bs = gcs.wait(lambda: (lambda m: m if m is not None and m.battery_remaining <= 36 else None)(
                gcs.get(1, "BATTERY_STATUS")), 6, "BATTERY_STATUS")  # fmt: skip
            assert bs.voltages[1:] == [65535] * 9 and 20_000 < bs.voltages[0] < 24_000  # the total in the first cell
            assert bs.current_consumed > 3000 and bs.time_remaining > 0
            assert bs.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
            assert gcs.command(1, mavlink.MAV_CMD_NAV_LAND) == 0
            gcs.wait(lambda: not gcs.armed(1), 30, "landed and disarmed")
            before = fleet.battery.remaining_pct(0)
            assert gcs.command(1, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == 0
            t_reboot = fleet.t
            gcs.wait(lambda: fleet.t - t_reboot >= 4.0, 5, "4 s of sim time: rebooted")
            gcs.wait_heartbeat(1)
            assert fleet.battery.remaining_pct(0) == before  # the pack stays in (docs/mavlink.md)
            # the battery failure (MAV_CMD_INJECT_FAILURE, unit BATTERY): OFF = no battery reported
            assert fleet.battery.inject_failure(0, mavlink.FAILURE_TYPE_OFF) == 0
            gone = gcs.wait(lambda: (lambda m: m if m.battery_remaining == -1 else None)(gcs.get(1, "SYS_STATUS")), 3,
                            "no battery")  # fmt: skip
            assert gone.voltage_battery == 65535 and gone.current_battery == -1
            assert not gone.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            assert gcs.command(1, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS) == 0
            off = gcs.wait(lambda: (lambda m: m if m is not None and m.battery_remaining == -1 else None)(
                gcs.get(1, "BATTERY_STATUS")), 3, "BATTERY_STATUS without a battery")  # fmt: skip
            assert off.voltages == [65535] * 10 and off.current_battery == -1
            assert fleet.battery.inject_failure(0, mavlink.FAILURE_TYPE_STUCK) == mavlink.MAV_RESULT_UNSUPPORTED
            assert fleet.battery.inject_failure(0, mavlink.FAILURE_TYPE_OK) == 0
            gcs.wait(lambda: gcs.get(1, "SYS_STATUS").battery_remaining == before, 3, "the battery back")
    finally:
        gcs.close()


def test_sitl_battery_options():
    p = argparse.ArgumentParser()
    sitl_cli.add_arguments(p)
    cfg = sitl_cli._fleet_config(p.parse_args(["--battery", "20", "--battery-drain", "90"]), None)
    assert (cfg.battery_start, cfg.battery_drain) == (20.0, 90.0) and cfg.validate() == []
    for bad in (["--battery", "150"], ["--battery-drain", "-3"], ["--battery", "nan"]):
        with pytest.raises(SystemExit):
            p.parse_args(bad)
    assert FleetConfig(battery_start=-1.0).validate() == ["battery_start: must be 0..100 %, got -1.0"]
