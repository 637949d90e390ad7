"""MAV_CMD_INJECT_FAILURE (MAVSDK's failure plugin) as PX4 answers it: DENIED unless SYS_FAILURE_EN is 1 (PX4's
mavlink receiver), then ACCEPTED for the failures simulated here (apps/sitl/failures.py), UNSUPPORTED otherwise;
FAILURE_TYPE_OK clears a unit. param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance (0 = all)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router
from flycam_sitl.apps.sitl.failures import (
    SUPPORTED,
    FailureState,
    FailureType,
    FailureUnit,
    GpsFault,
    apply_motor,
    finite_instance,
)

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

log = logging.getLogger("flycam_sitl.sitl")
ENABLE_PARAM = "SYS_FAILURE_EN"


class FailureCapability(Capability):
    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.state = FailureState()
        vehicle.on_reboot.append(lambda _b: self.clear())

    def register(self, router: Router) -> None:
        router.on_command(mavlink.MAV_CMD_INJECT_FAILURE, self._inject)

    def _inject(self, c: cmds.Command) -> cmds.Result:
        v = self.v
        if ENABLE_PARAM not in v.params:
            return cmds.UNSUPPORTED  # an autopilot without PX4's failure injection
        if int(v.params[ENABLE_PARAM]) != 1:
            return cmds.DENIED
        instance = finite_instance(c.param(3))
        if not c.finite(1, 2) or instance is None or c.param(1) != int(c.param(1)) or c.param(2) != int(c.param(2)):
            return cmds.DENIED
        try:
            unit, ftype = FailureUnit(int(c.param(1))), FailureType(int(c.param(2)))
        except ValueError:
            return cmds.UNSUPPORTED
        if ftype is not FailureType.OK and ftype not in SUPPORTED.get(unit, ()):
            return cmds.UNSUPPORTED
        log.info("vehicle %d: failure injected: %s %s (instance %d)", v.sysid, unit.name, ftype.name, instance)
        self.state.history.append((v.clock(), unit, ftype, instance))
        if unit is FailureUnit.SENSOR_GPS:
            self._gps(ftype)
        elif unit is FailureUnit.SYSTEM_MOTOR:
            if not apply_motor(self.state, ftype, instance):
                return cmds.DENIED
            v.arrays.motor_health[v.index] = self.state.motor_health()
        elif unit is FailureUnit.SYSTEM_BATTERY:
            return v.battery.inject_failure(v.index, int(ftype))
        elif unit is FailureUnit.SYSTEM_MAVLINK_SIGNAL:
            if ftype is FailureType.OFF:
                return cmds.ACCEPTED, lambda: self._mute(True)  # after the ACK is queued
            self._mute(False)
        return cmds.ACCEPTED

    def _gps(self, ftype: FailureType) -> None:
        v = self.v
        faults = v.arrays.gps_faults
        if ftype is FailureType.OK:
            self.state.gps = None
            self.state.position_lost = False
            faults.pop(v.index, None)
            return
        fault = GpsFault(ftype, v.clock(), v.arrays.position(v.index))
        self.state.gps = faults[v.index] = fault

    def _mute(self, on: bool) -> None:
        self.state.mavlink_off = on
        for link in self.v.links:
            link.muted = on

    def clear(self) -> None:
        """A reboot clears every injected failure (PX4 keeps none across a restart)."""
        v = self.v
        self.state = FailureState()
        v.arrays.motor_health[v.index] = 1.0
        v.arrays.gps_faults.pop(v.index, None)
        self._mute(False)
