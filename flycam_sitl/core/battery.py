"""Batched LiPo discharge model: current from the rotors' thrust, voltage from state of charge minus sag.

Pure numpy over (B,) arrays, one call per fleet frame. The pack (:class:`BatterySpec`, the airframe's ``[battery]``
table) has a capacity, a cell count, PX4's BAT1_V_CHARGED / BAT1_V_EMPTY cell voltages and an internal resistance
per cell. Current: an avionics current while the motors turn plus, per rotor, ``i_motor_max (T / f_max)^1.5``
(momentum theory: power ~ thrust^1.5, as PX4 SIH's SIM_BAT_I_MOT), with ``i_motor_max`` fitted so that a hover at
the airframe's weight draws ``hover_current``. Charge is coulomb-counted; the open-circuit cell voltage follows a
LiPo-shaped curve between v_empty (0 %) and v_charged (100 %); the terminal voltage is ``cells (ocv - r i)``.
Ideal rotors (f_max = inf, Lee 2010's actuators) have no thrust fraction: they draw nothing (the pack stays full).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

#: normalised open-circuit voltage of a LiPo cell against state of charge: 0 at v_empty, 1 at v_charged; steep at
#: both ends, a plateau between 20 and 80 % (the usual LiPo discharge curve at a mild load)
_OCV_SOC = np.array([0.0, 0.05, 0.10, 0.20, 0.40, 0.60, 0.80, 0.90, 1.0])
_OCV_NORM = np.array([0.0, 0.22, 0.34, 0.45, 0.55, 0.65, 0.80, 0.89, 1.0])
MAH_PER_AS = 1.0 / 3.6  # mAh in one ampere-second
#: sum over rotors of (T / f_max)^1.5 above which the motors count as turning (the avionics current flows: armed)
RUNNING_LOAD = 1e-9


@dataclass(frozen=True)
class BatterySpec:
    """A battery pack; the defaults are a Holybro X500-class 4S 5000 mAh LiPo (about 13 A at a 2 kg hover)."""

    capacity_mah: float = 5000.0  # BAT1_CAPACITY
    cells: int = 4  # BAT1_N_CELLS
    v_charged: float = 4.05  # V per cell at 100 % under a mild load (BAT1_V_CHARGED, PX4's default)
    v_empty: float = 3.6  # V per cell at 0 % (BAT1_V_EMPTY, PX4's default)
    r_internal: float = 0.008  # ohm per cell (BAT1_R_INTERNAL)
    hover_current: float = 13.0  # A drawn in a hover at the airframe's weight, avionics included
    idle_current: float = 0.5  # A drawn by the avionics while armed (PX4 SIH's SIM_BAT_I_IDLE)

    def validate(self) -> list[str]:
        p: list[str] = []
        if not (0.0 < self.capacity_mah <= 100_000.0):
            p.append(f"capacity_mah: must be in (0, 100000], got {self.capacity_mah!r}")
        if not (1 <= self.cells <= 16):
            p.append(f"cells: must be 1..16, got {self.cells!r}")
        if not (2.0 <= self.v_empty < self.v_charged <= 5.0):
            p.append(f"v_empty, v_charged: need 2 <= v_empty < v_charged <= 5 V, got {self.v_empty}, {self.v_charged}")
        if not (0.0 <= self.r_internal <= 0.2):
            p.append(f"r_internal: must be 0..0.2 ohm per cell, got {self.r_internal!r}")
        if not (0.0 <= self.idle_current < self.hover_current <= 1000.0):
            p.append(f"idle_current, hover_current: need 0 <= idle < hover <= 1000 A, got {self.idle_current}, "
                     f"{self.hover_current}")  # fmt: skip
        return p


def motor_current_max(spec: BatterySpec, hover_thrust_per_rotor: float, f_max: float) -> float:
    """Current of one rotor at full thrust (A) such that four rotors at ``hover_thrust_per_rotor`` and the avionics
    draw ``spec.hover_current``."""
    ratio = min(max(hover_thrust_per_rotor / f_max, 1e-6), 1.0)
    return float((spec.hover_current - spec.idle_current) / (4.0 * ratio**1.5))


def ocv_cell(soc: F64, v_empty: F64, v_charged: F64) -> F64:
    """Open-circuit cell voltage (V) at state of charge ``soc`` (0..1)."""
    norm = np.interp(np.clip(soc, 0.0, 1.0), _OCV_SOC, _OCV_NORM)
    out: F64 = v_empty + (v_charged - v_empty) * norm
    return out


class BatteryState:
    """Packs of B vehicles: parameters and state as (B,) float arrays (per vehicle, changed by parameters)."""

    def __init__(self, spec: BatterySpec, batch: int, i_motor_max: float, start: float = 1.0) -> None:
        def full(v: float) -> F64:
            return np.full(batch, float(v))

        self.capacity_mah = full(spec.capacity_mah)
        self.cells = full(spec.cells)
        self.v_charged = full(spec.v_charged)
        self.v_empty = full(spec.v_empty)
        self.r_cell = full(spec.r_internal)
        self.i_idle = full(spec.idle_current)
        self.i_motor_max = full(i_motor_max)
        self.drain_scale = full(1.0)  # charge counted this many times faster than the current (SIM_BAT_DRAIN)
        self.floor = full(0.0)  # the charge never falls below this (SIM_BAT_MIN_PCT / 100)
        self.soc = full(start)  # state of charge 0..1
        self.current = full(0.0)  # A
        self.voltage = self.cells * ocv_cell(self.soc, self.v_empty, self.v_charged)

    def set_charge(self, idx: int | NDArray[np.intp], soc: float | F64) -> None:
        """Set the state of charge (0..1) of some vehicles (a start charge, a battery swap)."""
        self.soc[idx] = np.clip(soc, 0.0, 1.0)
        self._voltage()

    def current_of(self, rotor: F64, f_max: F64, running: NDArray[np.bool_] | None = None) -> F64:
        """Pack current (A) of rotor thrusts ``rotor`` (B, 4) N against ``f_max`` (B,) N; zero where not running
        (None: where any rotor turns). Few numpy calls: this runs once per fleet frame."""
        load = rotor / f_max[:, None]
        np.abs(load, out=load)  # reversible ideal rotors draw for either sign
        np.minimum(load, 1.0, out=load)
        power = (load * np.sqrt(load)).sum(axis=1)
        on = power > RUNNING_LOAD if running is None else running
        amps: F64 = (power * self.i_motor_max + self.i_idle) * on
        return amps

    def step(self, rotor: F64, f_max: F64, running: NDArray[np.bool_] | None, dt: float) -> None:
        """Discharge over dt seconds at the current of the rotor thrusts (held over the interval)."""
        self.current = amps = self.current_of(rotor, f_max, running)
        self.soc -= amps * (dt * MAH_PER_AS) * self.drain_scale / self.capacity_mah
        np.maximum(self.soc, self.floor, out=self.soc)
        self._voltage()

    def _voltage(self) -> None:
        norm = np.interp(self.soc, _OCV_SOC, _OCV_NORM)  # soc stays in [0, 1]: the floor is >= 0, charges clip
        cell = self.v_empty + (self.v_charged - self.v_empty) * norm - self.r_cell * self.current
        self.voltage = self.cells * np.maximum(cell, 0.0)

    def consumed_mah(self) -> F64:
        """Charge drawn from the full pack (mAh; with SIM_BAT_DRAIN, as fast as the charge goes)."""
        out: F64 = (1.0 - self.soc) * self.capacity_mah
        return out

    def time_remaining(self) -> F64:
        """Seconds to empty at the present current (inf when no current flows)."""
        amps = np.where(self.current > 1e-6, self.current * self.drain_scale, np.nan)
        left: F64 = np.nan_to_num(self.soc * self.capacity_mah / MAH_PER_AS / amps, nan=np.inf)
        return left


def hover_endurance_s(spec: BatterySpec) -> float:
    """Seconds a full pack lasts in a hover at the airframe's weight (to 0 %)."""
    return spec.capacity_mah / MAH_PER_AS / spec.hover_current
