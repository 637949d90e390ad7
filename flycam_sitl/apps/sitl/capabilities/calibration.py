"""MAV_CMD_PREFLIGHT_CALIBRATION as PX4's commander answers it in SITL (MAVSDK's calibration plugin, QGC).

ACCEPTED, then the "[cal] ..." STATUSTEXT protocol (version 2) that clients parse, spread over sim time:

- gyro (param1 = 1) and level horizon (param5 = 2): started, progress <10>..<100>, done. The simulated sensors have
  no bias, so there is nothing to store.
- accelerometer (param5 = 1) and magnetometer (param2 = 1): PX4 wants the vehicle held still on each of its six
  sides. The simulated vehicle sits level on the ground, so, as in PX4 SITL, only the "down" side is detected;
  every later detection is "down side already completed", and after five of them the calibration fails with
  "timeout: no motion" (PX4's calibrate_from_orientation).
- all parameters 0 while one runs: "[cal] calibration cancelled".

NaN counts as 0 (MAVSDK sends param6/7 NaN). Armed or already calibrating: TEMPORARILY_REJECTED; other
calibrations (baro, radio, ESC, airspeed): UNSUPPORTED.
Only the PX4 personality has it (ArduPilot's calibration is another protocol).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import commands as cmds
from flycam_sitl.apps.sitl.capabilities.base import Capability, Router

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.vehicle import Vehicle

INFO, CRITICAL = int(mavlink.MAV_SEVERITY_INFO), int(mavlink.MAV_SEVERITY_CRITICAL)
STEP_S = 0.2  # sim seconds between two progress messages of gyro / level
STILL_S = 2.0  # sim seconds PX4 needs the vehicle still to detect an orientation
MAX_ORIENTATION_FAILURES = 5  # PX4: fails when orientation_failures > 4
SIDES = "back front left right up down"


class Sensor(enum.Enum):
    """The calibrations simulated, by the name PX4 puts in its "[cal]" messages."""

    GYRO = "gyro"
    LEVEL = "level"
    ACCEL = "accel"
    MAG = "mag"


@dataclass
class Script:
    """The STATUSTEXTs still to send: (sim time due, severity, text), in order."""

    lines: list[tuple[float, int, str]] = field(default_factory=list)

    def add(self, t: float, severity: int, text: str) -> float:
        self.lines.append((t, severity, text))
        return t


def _sensor(c: cmds.Command) -> Sensor | None:
    if c.param(1) == 1:
        return Sensor.GYRO
    if c.param(2) == 1:
        return Sensor.MAG
    if c.param(5) == 1:
        return Sensor.ACCEL
    if c.param(5) == 2:
        return Sensor.LEVEL
    return None


def script(sensor: Sensor, t0: float) -> Script:
    """What PX4 says during a calibration of ``sensor`` started at sim time ``t0`` on a vehicle at rest, level."""
    s = Script()
    t = s.add(t0, INFO, f"[cal] calibration started: 2 {sensor.value}")
    if sensor in (Sensor.GYRO, Sensor.LEVEL):
        for pct in range(10, 101, 10):
            t = s.add(t + STEP_S, INFO, f"[cal] progress <{pct}>")
        s.add(t + STEP_S, INFO, f"[cal] calibration done: {sensor.value}")
        return s
    t = s.add(t + 0.02, INFO, f"[cal] pending: {SIDES}")
    t = s.add(t + 0.02, INFO, "[cal] hold vehicle still on a pending side")
    for _ in range(2):  # PX4 sends these twice so that a GCS gets them
        t = s.add(t + STILL_S / 2, INFO, "[cal] down orientation detected")
    t = s.add(t + STILL_S, INFO, "[cal] progress <17>")
    for _ in range(2):
        t = s.add(t + 0.02, INFO, "[cal] down side done, rotate to a different side")
    for _ in range(MAX_ORIENTATION_FAILURES):
        t = s.add(t + 0.2, INFO, f"[cal] pending: {SIDES.removesuffix(' down')}")
        t = s.add(t + 0.02, INFO, "[cal] hold vehicle still on a pending side")
        t = s.add(t + STILL_S, INFO, "[cal] down side already completed")
    s.add(t + 0.02, CRITICAL, "[cal] calibration failed: timeout: no motion")
    return s


class CalibrationCapability(Capability):
    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.running: Script | None = None
        vehicle.on_reboot.append(lambda _b: self._stop())

    def register(self, router: Router) -> None:
        if self.v.personality.name == "px4":
            router.on_command(mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, self._command)

    def _stop(self) -> None:
        self.running = None

    def _command(self, c: cmds.Command) -> cmds.Result:
        if all(p == 0 or math.isnan(p) for p in c.params):  # MAVSDK leaves param6/7 NaN
            if self.running is None:
                return cmds.DENIED  # nothing to cancel
            self.running = None
            return cmds.ACCEPTED, lambda: self.v.say(CRITICAL, "[cal] calibration cancelled")
        if self.v.armed or self.running is not None:
            return cmds.TEMPORARILY_REJECTED
        sensor = _sensor(c)
        if sensor is None:
            return cmds.UNSUPPORTED
        self.running = script(sensor, self.v.clock())
        return cmds.ACCEPTED, lambda: self.tick(self.v.clock())

    def tick(self, t: float) -> None:
        """Send the STATUSTEXTs that are due (called from the vehicle's 10 Hz timers and after the ACK)."""
        run = self.running
        while run is not None and run.lines and run.lines[0][0] <= t:
            _, severity, text = run.lines.pop(0)
            self.v.say(severity, text)
        if run is not None and not run.lines and self.running is run:
            self.running = None
