"""The batched discharge model (core/battery.py), the [battery] airframe table and PX4's COM_LOW_BAT_ACT table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.apps.sitl.battery import BatteryLevel
from flycam_sitl.apps.sitl.personality.px4.battery import battery_action
from flycam_sitl.apps.sitl.personality.px4.failsafe import OffboardLossAction
from flycam_sitl.core.battery import BatterySpec, BatteryState, hover_endurance_s, motor_current_max, ocv_cell

X500 = load_airframe("x500")
HOVER = X500.hover_thrust / 4.0  # N per rotor
FMAX = X500.rotor_max_thrust


def _pack(batch: int = 1, start: float = 1.0) -> BatteryState:
    spec = X500.battery
    return BatteryState(spec, batch, motor_current_max(spec, HOVER, FMAX), start)


def _hover(b: BatteryState, seconds: float, dt: float = 1.0, thrust: float = HOVER) -> None:
    rotor = np.full((b.soc.size, 4), thrust)
    for _ in range(int(round(seconds / dt))):
        b.step(rotor, np.full(b.soc.size, FMAX), np.ones(b.soc.size, dtype=bool), dt)


def test_x500_pack_and_hover_current():
    assert X500.battery == BatterySpec(5000.0, 4, 4.05, 3.6, 0.008, 13.0, 0.5)
    b = _pack()
    _hover(b, 1.0)
    assert b.current[0] == pytest.approx(13.0, rel=1e-9)  # the fit: four rotors at the weight + avionics
    assert b.voltage[0] == pytest.approx(4 * (4.05 - 0.008 * 13.0), abs=0.02)  # full pack minus 0.42 V of sag


def test_hover_discharge_time_is_plausible_for_a_4s_5000mah_pack():
    b = _pack()
    t = 0.0
    while b.soc[0] > 0.15:  # to PX4's BAT_LOW_THR
        _hover(b, 10.0, dt=10.0)
        t += 10.0
    assert 17 * 60 <= t <= 21 * 60  # 19.6 min to 15 % (Holybro quotes ~18 min of flight for the X500 V2 kit)
    assert hover_endurance_s(X500.battery) == pytest.approx(5000 * 3.6 / 13.0)  # 23.1 min to empty
    _hover(b, 600.0, dt=10.0)
    assert b.soc[0] == 0.0 and b.voltage[0] == pytest.approx(4 * (3.6 - 0.104), abs=1e-6)  # never below 0 %


def test_voltage_monotone_in_charge_and_sag_linear_in_current():
    soc = np.linspace(0.0, 1.0, 201)
    v = ocv_cell(soc, np.full(201, 3.6), np.full(201, 4.05))
    assert v[0] == 3.6 and v[-1] == 4.05 and np.all(np.diff(v) > 0)  # strictly rising between the PX4 voltages
    b = _pack(batch=3, start=0.5)
    rotor = np.array([[0.0] * 4, [HOVER] * 4, [FMAX] * 4])
    b.step(rotor, np.full(3, FMAX), np.ones(3, dtype=bool), 1e-9)
    assert b.current[0] == pytest.approx(0.5) and b.current[2] > 2.0 * b.current[1]  # idle; power ~ thrust^1.5
    ocv = 4 * ocv_cell(b.soc, b.v_empty, b.v_charged)
    assert ocv - b.voltage == pytest.approx(4 * 0.008 * b.current)  # sag = cells * r * i
    assert b.voltage[2] < b.voltage[1] < b.voltage[0]


def test_no_drain_while_the_motors_stop_drain_scale_and_floor():
    b = _pack(batch=3, start=0.8)
    b.drain_scale[1] = 10.0
    b.floor[2] = 0.795
    rotor = np.full((3, 4), HOVER)
    b.step(rotor, np.full(3, FMAX), np.array([False, True, True]), 10.0)
    assert b.soc[0] == 0.8 and b.current[0] == 0.0  # motors stopped: nothing drawn
    assert 0.8 - b.soc[1] == pytest.approx(10.0 * 13.0 * 10.0 / 3.6 / 5000.0)  # 10 x the coulomb count
    assert b.soc[2] == pytest.approx(0.795)  # held at the floor (SIM_BAT_MIN_PCT)
    b.set_charge(np.array([0, 1]), 0.3)
    assert list(b.soc[:2]) == [0.3, 0.3] and b.consumed_mah()[0] == pytest.approx(3500.0)
    left = b.time_remaining()
    assert np.isinf(left[0]) and left[1] == pytest.approx(0.3 * 5000 * 3.6 / 13.0 / 10.0)  # at 10 x the drain


def test_battery_spec_validation_and_toml(tmp_path: Path):
    assert BatterySpec().validate() == []
    bad = BatterySpec(capacity_mah=0.0, cells=0, v_charged=3.5, v_empty=3.6, r_internal=0.5, hover_current=0.2)
    assert len(bad.validate()) == 5
    src = (Path(__file__).parents[1] / "vehicles" / "x500.toml").read_text()
    for field, value, message in [("cells", "0", "battery.cells"), ("v_empty", "4.1", "battery.v_empty"),
                                  ("capacity_mah", "-5", "battery.capacity_mah"), ("volts", "3", "unknown field")]:
        p = tmp_path / f"{field}.toml"
        p.write_text(_with(src, field, value))
        with pytest.raises(ConfigError, match=message):
            load_airframe(p)


def _with(src: str, field: str, value: str) -> str:
    """x500.toml with one [battery] field replaced (or added)."""
    lines = src.splitlines()
    start = lines.index("[battery]")
    for k in range(start + 1, len(lines)):
        if lines[k].split("=")[0].strip() == field:
            lines[k] = f"{field} = {value}"
            return "\n".join(lines) + "\n"
    lines.insert(start + 1, f"{field} = {value}")
    return "\n".join(lines) + "\n"


def test_com_low_bat_act_table_is_px4s():
    ret, land = OffboardLossAction.RETURN, OffboardLossAction.LAND
    table = {act: [battery_action(act, lv) for lv in BatteryLevel] for act in range(4)}
    assert table == {0: [None, None, None, None], 1: [None, None, ret, ret], 2: [None, None, land, land],
                     3: [None, None, ret, land]}  # fmt: skip
    assert battery_action(7, BatteryLevel.CRITICAL) is None  # not a value PX4 has
