"""The fleet's batteries: the core discharge model (core/battery.py) stepped once per frame for every vehicle, the
battery parameters of each vehicle mapped onto its pack, the warning levels, the readings telemetry packs, and the
battery failure of MAV_CMD_INJECT_FAILURE.

Parameters: PX4's BAT1_CAPACITY, BAT1_N_CELLS, BAT1_V_CHARGED, BAT1_V_EMPTY, BAT1_R_INTERNAL, BAT_LOW_THR,
BAT_CRIT_THR, BAT_EMERGEN_THR (personality/px4/battery.py, px4/params.py; a personality without them flies the
airframe's pack) and, on every vehicle, the simulator's SIM_BAT_START (charge at boot, %; setting it swaps in a pack at
that charge), SIM_BAT_DRAIN (s: a hover empties a full pack in that time; 0 = the physical rate) and SIM_BAT_MIN_PCT
(the charge never falls below it, as PX4 SIH's). The warning level only rises, as PX4's battery library; a new pack
(SIM_BAT_START), a reconnection or a reboot re-evaluates it. The charge survives a reboot (the pack stays in).
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.adapters.mavlink.params import REAL32, ParamSpec, ParamTable
from flycam_sitl.adapters.mavlink.telemetry_battery import DISCONNECTED, UINT16_MAX, BatteryReading
from flycam_sitl.core.airframe import P_FMAX
from flycam_sitl.core.battery import MAH_PER_AS, BatteryState, motor_current_max
from flycam_sitl.core.state import SL_ROTOR

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.config import FleetConfig
    from flycam_sitl.apps.sitl.fleet import Fleet
    from flycam_sitl.apps.sitl.vehicle import Vehicle


class BatteryLevel(enum.IntEnum):
    """PX4's battery_status warning levels."""

    NONE = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3


CHARGE_STATE = {
    BatteryLevel.NONE: mavlink.MAV_BATTERY_CHARGE_STATE_OK,
    BatteryLevel.LOW: mavlink.MAV_BATTERY_CHARGE_STATE_LOW,
    BatteryLevel.CRITICAL: mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL,
    BatteryLevel.EMERGENCY: mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
}
_CHARGE_STATE_OF_LEVEL = np.array([CHARGE_STATE[BatteryLevel(k)] for k in range(len(BatteryLevel))], np.int64)
#: PX4's default thresholds (remaining fraction), BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR
THRESHOLDS = {"BAT_LOW_THR": 0.15, "BAT_CRIT_THR": 0.07, "BAT_EMERGEN_THR": 0.05}


def sim_battery_params(config: FleetConfig) -> list[ParamSpec]:
    """The SIM_BAT_* parameters of every vehicle, with the fleet-wide settings (``sitl --battery ...``) as defaults."""
    return [
        ParamSpec("SIM_BAT_START", REAL32, config.battery_start, 0.0, 100.0,
                  "battery charge at boot (%); setting it puts in a pack at that charge"),
        ParamSpec("SIM_BAT_DRAIN", REAL32, config.battery_drain, 0.0, 86400.0,
                  "s for a hover to empty a full pack (drain speed-up; 0 = the physical rate)"),
        ParamSpec("SIM_BAT_MIN_PCT", REAL32, 0.0, 0.0, 100.0, "the charge never falls below this (%), as PX4 SIH's"),
    ]  # fmt: skip


class FleetBattery:
    """The batteries of a fleet: one (B,) core model, per-vehicle levels and connection state."""

    def __init__(self, fleet: Fleet) -> None:
        air = fleet.airframe
        n = fleet.n
        self.spec = spec = air.battery
        i_max = motor_current_max(spec, air.hover_thrust / 4.0, air.rotor_max_thrust)
        self.model = BatteryState(spec, n, i_max, fleet.config.battery_start / 100.0)
        self.arrays = fleet.arrays
        self.thresholds = np.tile([THRESHOLDS["BAT_LOW_THR"], THRESHOLDS["BAT_CRIT_THR"],
                                   THRESHOLDS["BAT_EMERGEN_THR"]], (n, 1))  # fmt: skip
        self.level = np.zeros(n, dtype=np.int64)  # warning level (only rises)
        self.announced = np.zeros(n, dtype=np.int64)  # the level the autopilot last acted on (px4/battery.py)
        self.at_arming = np.zeros(n, dtype=np.int64)  # the level when the vehicle was armed
        self.armed_at = np.full(n, math.nan)  # armed_time of that arming
        self.connected = np.ones(n, dtype=bool)
        self.drain_s = np.full(n, fleet.config.battery_drain)  # SIM_BAT_DRAIN
        for v in fleet.vehicles:
            self.attach(v)

    # ------------------------------------------------------------ per vehicle
    def attach(self, v: Vehicle) -> None:
        """Give vehicle v its battery: its parameters now and on every change, the checks, the reboot hook."""
        i, params = v.index, v.params
        v.battery = self
        for name in ("BAT1_CAPACITY", "BAT1_N_CELLS", "BAT1_V_CHARGED", "BAT1_V_EMPTY", "BAT1_R_INTERNAL",
                     *THRESHOLDS, "SIM_BAT_DRAIN", "SIM_BAT_MIN_PCT"):  # fmt: skip
            if name in params:
                self._param(i, name, params[name])
        params.on_change.append(lambda name, value: self._param(i, name, value))
        params.checks.append(lambda name, value: self._check(params, name, value))
        v.on_reboot.append(self._rebooted)
        self.level[i] = self._level_now(i)

    def _param(self, i: int, name: str, value: float) -> None:
        m = self.model
        fields = {"BAT1_CAPACITY": m.capacity_mah, "BAT1_N_CELLS": m.cells, "BAT1_V_CHARGED": m.v_charged,
                  "BAT1_V_EMPTY": m.v_empty, "BAT1_R_INTERNAL": m.r_cell}  # fmt: skip
        if name in fields:
            fields[name][i] = value
        elif name in THRESHOLDS:
            self.thresholds[i, list(THRESHOLDS).index(name)] = value
        elif name == "SIM_BAT_START":
            m.set_charge(i, value / 100.0)
            self.level[i] = self._level_now(i)  # a new pack
            self.announced[i] = min(self.announced[i], self.level[i])
        elif name == "SIM_BAT_MIN_PCT":
            m.floor[i] = value / 100.0
        elif name == "SIM_BAT_DRAIN":
            self.drain_s[i] = value
        else:
            return
        drain = float(self.drain_s[i])  # a hover empties the pack in SIM_BAT_DRAIN s: scale the coulomb count
        endurance = float(m.capacity_mah[i]) / MAH_PER_AS / self.spec.hover_current
        m.drain_scale[i] = endurance / drain if drain > 0 else 1.0

    @staticmethod
    def _check(params: ParamTable, name: str, value: float) -> str | None:
        """Combinations PX4 documents as invalid: V_EMPTY < V_CHARGED, EMERGEN < CRIT < LOW."""

        def other(n: str) -> float:
            return value if n == name else (params[n] if n in params else math.nan)

        if name in ("BAT1_V_EMPTY", "BAT1_V_CHARGED") and not other("BAT1_V_EMPTY") < other("BAT1_V_CHARGED"):
            return f"{name}: BAT1_V_EMPTY must stay below BAT1_V_CHARGED"
        if name in THRESHOLDS:
            low, crit, emerg = (other(n) for n in THRESHOLDS)
            if not emerg < crit < low:
                return f"{name}: need BAT_EMERGEN_THR < BAT_CRIT_THR < BAT_LOW_THR"
        return None

    def _rebooted(self, i: int) -> None:
        """A reboot keeps the pack: the battery library starts again from its charge."""
        self.level[i] = self._level_now(i)
        self.announced[i] = 0
        self.armed_at[i] = math.nan

    def _level_now(self, i: int) -> int:
        soc = float(self.model.soc[i])
        low, crit, emerg = self.thresholds[i]
        return int(BatteryLevel.EMERGENCY if soc < emerg else BatteryLevel.CRITICAL if soc < crit
                   else BatteryLevel.LOW if soc < low else BatteryLevel.NONE)  # fmt: skip

    # ------------------------------------------------------------ per frame
    def step(self, frame_dt: float) -> None:
        """Discharge every pack over one frame at its rotors' current; raise the warning levels (vectorised)."""
        m = self.model
        m.step(self.arrays.state.data[:, SL_ROTOR], self.arrays.params[:, P_FMAX], None, frame_dt)
        below = (m.soc[:, None] < self.thresholds).sum(axis=1)
        np.maximum(self.level, below, out=self.level)

    # ------------------------------------------------------------ readings
    def remaining_pct(self, i: int) -> int:
        """Remaining charge (%) of vehicle i; -1 when the battery is disconnected."""
        return int(math.ceil(float(self.model.soc[i]) * 100.0 - 1e-9)) if self.connected[i] else -1

    def reading(self, i: int) -> BatteryReading:
        """What vehicle i's battery monitor reports (telemetry_battery.py packs it)."""
        if not self.connected[i]:
            return DISCONNECTED
        m = self.model
        soc, amps, cap = float(m.soc[i]), float(m.current[i]), float(m.capacity_mah[i])
        drain = amps * float(m.drain_scale[i])
        left = soc * cap / MAH_PER_AS / drain if drain > 1e-6 else math.inf
        level = BatteryLevel(int(self.level[i]))
        return BatteryReading(True, float(m.voltage[i]), amps, soc, (1.0 - soc) * cap, left, CHARGE_STATE[level])

    def sys_status_columns(self, idx: NDArray[np.int64]) -> tuple[NDArray[np.bool_], NDArray[np.int64]] | None:
        """SYS_STATUS's battery part of the vehicles ``idx`` at once, equal to what ``telemetry_battery.healthy``
        and ``sys_status_fields`` give for each one's :meth:`reading`: (the battery health bit, (k, 3) voltage mV,
        current cA, remaining %). None if a connected pack's value is not finite (the per-reading path decides)."""
        m = self.model
        conn = self.connected[idx]
        volt, amps, soc = m.voltage[idx], m.current[idx], m.soc[idx]
        if not bool(np.all(~conn | (np.isfinite(volt) & np.isfinite(amps) & np.isfinite(soc)))):
            return None
        volt, amps, soc = (np.where(conn, c, 0.0) for c in (volt, amps, soc))  # a disconnected pack's may be NaN
        out = np.empty((len(idx), 3), np.int64)  # Python's round and np.rint both round half to even
        out[:, 0] = np.minimum(np.maximum(np.rint(volt * 1000.0), 0.0), UINT16_MAX - 1)
        out[:, 1] = np.minimum(np.maximum(np.rint(amps * 100.0), 0.0), 32767)
        out[:, 2] = np.minimum(np.maximum(np.ceil(soc * 100.0 - 1e-9), 0.0), 100)
        out[~conn] = (UINT16_MAX, -1, -1)
        healthy = conn & (_CHARGE_STATE_OF_LEVEL[self.level[idx]] < mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL)
        return healthy, out

    # ------------------------------------------------------------ failures
    def inject_failure(self, vehicle_index: int, failure_type: int) -> int:
        """MAV_CMD_INJECT_FAILURE, unit FAILURE_UNIT_SYSTEM_BATTERY: FAILURE_TYPE_OFF disconnects the battery (PX4:
        SYS_STATUS voltage UINT16_MAX, current and remaining -1; BATTERY_STATUS voltages unknown), FAILURE_TYPE_OK
        reconnects it (the level is evaluated again); other types UNSUPPORTED. Returns a MAV_RESULT. The motors keep
        their power: only the monitoring fails."""
        i = vehicle_index
        if failure_type == mavlink.FAILURE_TYPE_OFF:
            self.connected[i] = False
        elif failure_type == mavlink.FAILURE_TYPE_OK:
            if not self.connected[i]:
                self.connected[i] = True
                self.level[i] = self._level_now(i)
                self.announced[i] = min(self.announced[i], self.level[i])
        else:
            return cmds.UNSUPPORTED
        return cmds.ACCEPTED
