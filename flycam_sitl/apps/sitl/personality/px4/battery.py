"""PX4's battery failsafe (commander/failsafe/failsafe.cpp, fromBatteryWarningActParam) and the BAT1_* parameters.

The fleet's battery (apps/sitl/battery.py) raises each vehicle's warning level LOW / CRITICAL / EMERGENCY as the
remaining charge falls below BAT_LOW_THR / BAT_CRIT_THR / BAT_EMERGEN_THR. On each new level, once, PX4 says why
(STATUSTEXT "Low battery level, return advised", "Critical battery level, land now", "Emergency battery level, land
immediately") and takes the COM_LOW_BAT_ACT action: 0 warning only; 1 (deprecated) Return at critical and emergency;
2 Land at critical and emergency; 3 Return at critical, Land at emergency. A level no worse than the one at arming
only warns (PX4: a pack armed already low does not failsafe for that level). Actions need the vehicle armed and in
the air; they go through ``PX4Failsafe.failsafe_action``.
"""

from __future__ import annotations

import enum

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.adapters.mavlink.params import INT32, REAL32, ParamSpec
from flycam_sitl.apps.sitl.battery import BatteryLevel
from flycam_sitl.apps.sitl.personality.px4.failsafe import OffboardLossAction, PX4Failsafe
from flycam_sitl.core.airframe import Airframe


class LowBatteryAction(enum.IntEnum):
    """COM_LOW_BAT_ACT values."""

    WARNING = 0
    RETURN = 1  # deprecated in PX4, still honoured
    LAND = 2
    RETURN_OR_LAND = 3


#: per level: severity, PX4's text, the cause in the failsafe text
_TEXTS = {
    BatteryLevel.LOW: (mavlink.MAV_SEVERITY_WARNING, "Low battery level, return advised", "low battery level"),
    BatteryLevel.CRITICAL: (mavlink.MAV_SEVERITY_CRITICAL, "Critical battery level, land now",
                            "critical battery level"),
    BatteryLevel.EMERGENCY: (mavlink.MAV_SEVERITY_EMERGENCY, "Emergency battery level, land immediately",
                             "emergency battery level"),
}  # fmt: skip
_RETURN, _LAND = OffboardLossAction.RETURN, OffboardLossAction.LAND
_ACTIONS = {  # (action, level) -> the failsafe action (missing: warning only)
    (LowBatteryAction.RETURN, BatteryLevel.CRITICAL): _RETURN,
    (LowBatteryAction.RETURN, BatteryLevel.EMERGENCY): _RETURN,
    (LowBatteryAction.LAND, BatteryLevel.CRITICAL): _LAND,
    (LowBatteryAction.LAND, BatteryLevel.EMERGENCY): _LAND,
    (LowBatteryAction.RETURN_OR_LAND, BatteryLevel.CRITICAL): _RETURN,
    (LowBatteryAction.RETURN_OR_LAND, BatteryLevel.EMERGENCY): _LAND,
}
_MODE_OF = {_RETURN: FlightMode.RTL, _LAND: FlightMode.LAND}


def battery_action(com_low_bat_act: float, level: BatteryLevel) -> OffboardLossAction | None:
    """The failsafe action of COM_LOW_BAT_ACT at a warning level; None: a warning only."""
    try:
        act = LowBatteryAction(int(com_low_bat_act))
    except ValueError:
        return None
    return _ACTIONS.get((act, level))


def battery_specs(airframe: Airframe) -> list[ParamSpec]:
    """BAT1_* with the airframe's pack as defaults (PX4's names and units; ranges where the model needs them)."""
    b = airframe.battery
    return [
        ParamSpec("BAT1_CAPACITY", REAL32, b.capacity_mah, 100.0, 100_000.0, "battery 1 capacity (mAh)"),
        ParamSpec("BAT1_N_CELLS", INT32, b.cells, 1, 16, "number of cells of battery 1"),
        ParamSpec("BAT1_V_CHARGED", REAL32, b.v_charged, 2.0, 5.0, "full cell voltage (V, mild load)"),
        ParamSpec("BAT1_V_EMPTY", REAL32, b.v_empty, 2.0, 5.0, "empty cell voltage (V)"),
        ParamSpec("BAT1_R_INTERNAL", REAL32, b.r_internal, 0.0, 0.2, "internal resistance per cell (ohm)"),
    ]


def battery_failsafe(p: PX4Failsafe) -> None:
    """10 Hz while armed: act once on each new warning level of the vehicle's battery."""
    v = p.v
    bat = v.battery
    if bat is None or not bat.connected[v.index]:
        return
    i = v.index
    level = int(bat.level[i])  # the BatteryLevel enum only when something is to be done (a 10 Hz hot path)
    if bat.armed_at[i] != v.armed_time:  # a new arming (NaN after a boot)
        bat.armed_at[i] = v.armed_time
        bat.at_arming[i] = level
    if level <= bat.announced[i]:
        return
    level = BatteryLevel(level)
    bat.announced[i] = level
    severity, text, cause = _TEXTS[level]
    v.say(severity, text)
    worse = level > bat.at_arming[i]
    action = battery_action(v.params["COM_LOW_BAT_ACT"], level) if worse else None
    if action is None or v.landed() or (v.failsafe and v.mode is _MODE_OF[action]):
        return
    p.failsafe_action(action, f"Failsafe activated: {cause}, {action.name.lower()}")
