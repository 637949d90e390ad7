"""Battery telemetry as PX4 packs it: SYS_STATUS's battery fields and BATTERY_STATUS (147).

PX4 (src/modules/mavlink/streams/SYS_STATUS.hpp, BATTERY_STATUS.hpp): SYS_STATUS carries the pack voltage (mV),
current (cA) and ceil(remaining %), or UINT16_MAX / -1 / -1 when no battery is connected; BATTERY_STATUS has the
total voltage in voltages[0] (a power module knows no cell voltages; the other cells UINT16_MAX, the extension
cells 0), current_consumed (mAh), battery_remaining (rounded %), time_remaining (s, 0 = unknown) and the charge state
from the battery's warning level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

if TYPE_CHECKING:
    from flycam_sitl.adapters.mavlink.telemetry import Snapshot, VehicleView

UINT16_MAX = 65535


@dataclass(frozen=True)
class BatteryReading:
    """What the vehicle's battery monitor reports (apps/sitl/battery.py fills it from core/battery.py)."""

    connected: bool
    voltage: float  # V, the pack under load
    current: float  # A
    remaining: float  # 0..1
    consumed_mah: float
    time_remaining_s: float  # s at the present current; inf = unknown
    charge_state: int  # MAV_BATTERY_CHARGE_STATE


DISCONNECTED = BatteryReading(False, 0.0, 0.0, 0.0, 0.0, math.inf, mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED)


def sys_status_fields(r: BatteryReading) -> tuple[int, int, int]:
    """(voltage_battery mV, current_battery cA, battery_remaining %) of SYS_STATUS."""
    if not r.connected:
        return UINT16_MAX, -1, -1
    mv = int(min(max(round(r.voltage * 1000.0), 0), UINT16_MAX - 1))
    ca = int(min(max(round(r.current * 100.0), 0), 32767))
    return mv, ca, int(min(max(math.ceil(r.remaining * 100.0 - 1e-9), 0), 100))


def healthy(r: BatteryReading) -> bool:
    """SYS_STATUS's battery health bit: connected and not critically low."""
    return r.connected and r.charge_state < mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL


def battery_status(s: Snapshot, b: int, v: VehicleView) -> mavlink.MAVLink_message:
    r = v.battery_reading()
    cells = [UINT16_MAX] * 10
    if r.connected:
        cells[0] = int(min(max(round(r.voltage * 1000.0), 0), UINT16_MAX - 1))
        current = int(min(max(round(r.current * 100.0), 0), 32767))
        consumed = int(min(round(r.consumed_mah), 2**31 - 1))
        remaining = int(min(max(round(r.remaining * 100.0), 0), 100))
        left = max(int(r.time_remaining_s), 1) if math.isfinite(r.time_remaining_s) else 0
    else:
        current, consumed, remaining, left = -1, -1, -1, 0
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells, current, consumed, -1,
        remaining, min(left, 2**31 - 1), r.charge_state, [0, 0, 0, 0], mavlink.MAV_BATTERY_MODE_UNKNOWN, 0,
    )  # fmt: skip
