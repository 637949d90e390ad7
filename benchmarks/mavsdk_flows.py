"""MAVSDK-Python's offboard_position_velocity_ned.py, offboard_position_ned.py and goto.py flows, re-written for the
native ``mavsdk`` binding, flown against ``flycam-sitl sitl --vehicles 1`` (started here); prints the peak tilt and
speeds each flow reached as one JSON object per flow and a summary on the last line.

    python benchmarks/mavsdk_flows.py [--speed K] [--envelope 0|1]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry


class Peaks:
    """Samples attitude and velocity at 20 Hz (wall) in a thread."""

    def __init__(self, tel: Telemetry) -> None:
        self.tel, self.tilt, self.hspeed, self.vdown, self.vup = tel, 0.0, 0.0, 0.0, 0.0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            a, v = self.tel.attitude_euler(), self.tel.position_velocity_ned().velocity
            tilt = math.degrees(math.acos(math.cos(math.radians(a.roll_deg)) * math.cos(math.radians(a.pitch_deg))))
            self.tilt = max(self.tilt, tilt)
            self.hspeed = max(self.hspeed, math.hypot(v.north_m_s, v.east_m_s))
            self.vdown, self.vup = max(self.vdown, v.down_m_s), max(self.vup, -v.down_m_s)
            time.sleep(0.05)

    def stop(self) -> dict[str, float]:
        self._stop.set()
        self._t.join()
        return {"tilt_deg": round(self.tilt, 1), "hspeed_m_s": round(self.hspeed, 2),
                "descent_m_s": round(self.vdown, 2), "climb_m_s": round(self.vup, 2)}


def _sleep(sim_s: float, speed: float) -> None:
    time.sleep(sim_s / speed)


def _takeoff(tel: Telemetry, act: Action) -> None:
    while not tel.health().is_armable:
        time.sleep(0.1)
    act.arm()
    act.takeoff()
    while tel.position_velocity_ned().position.down_m > -2.3:
        time.sleep(0.1)


def _land(tel: Telemetry, act: Action) -> None:
    act.land()
    deadline = time.monotonic() + 120
    while tel.armed() and time.monotonic() < deadline:
        time.sleep(0.1)


def position_velocity_ned(tel: Telemetry, act: Action, off: Offboard, speed: float) -> None:
    act.arm()
    off.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    off.start()
    off.set_position_velocity_ned(PositionNedYaw(0.0, 0.0, -10.0, 0.0), VelocityNedYaw(0.0, 0.0, -1.0, 0.0))
    _sleep(10, speed)
    off.set_position_velocity_ned(PositionNedYaw(50.0, 0.0, -10.0, 0.0), VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
    _sleep(20, speed)
    off.set_position_velocity_ned(PositionNedYaw(0.0, 0.0, -10.0, 90.0), VelocityNedYaw(-1.0, 0.0, 0.0, 90.0))
    _sleep(20, speed)
    off.set_position_velocity_ned(PositionNedYaw(0.0, 0.0, 0.0, 90.0), VelocityNedYaw(0.0, 0.0, 1.0, 90.0))
    _sleep(10, speed)
    off.stop()


def position_ned(tel: Telemetry, act: Action, off: Offboard, speed: float) -> None:
    act.arm()
    off.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    off.start()
    for sp in ((0.0, 0.0, -5.0, 0.0), (5.0, 0.0, -5.0, 90.0), (5.0, 10.0, -5.0, 90.0), (0.0, 10.0, -5.0, 180.0),
               (0.0, 0.0, -5.0, 0.0)):
        off.set_position_ned(PositionNedYaw(*sp))
        _sleep(10, speed)
    off.stop()
    _land(tel, act)


def goto(tel: Telemetry, act: Action, off: Offboard, speed: float) -> None:
    _takeoff(tel, act)
    _sleep(1, speed)
    home = tel.position()
    alt = home.absolute_altitude_m + 20.0  # goto.py: 20 m above the start, to a point ~ 100 m away
    act.goto_location(home.latitude_deg + 0.0009, home.longitude_deg, alt, 0.0)
    _sleep(40, speed)
    _land(tel, act)


FLOWS = {"offboard_position_velocity_ned": position_velocity_ned, "offboard_position_ned": position_ned,
         "goto": goto}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--envelope", type=int, default=1)
    args = ap.parse_args()
    summary = {}
    port = 20000 + (os.getpid() % 500) * 4  # not 14540: the machine is shared
    for name, flow in FLOWS.items():
        sitl = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "sitl", "--vehicles", "1", "--speed",
                                 str(args.speed), "--gcs-port", "0", "--base-port", str(port),
                                 "--api-local-base", str(port + 1)], stdout=subprocess.DEVNULL)
        try:
            m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            m.add_any_connection(f"udpin://127.0.0.1:{port}")
            s = m.first_autopilot(20.0)
            if s is None:
                raise SystemExit("no autopilot")
            tel, act, off = Telemetry(s), Action(s), Offboard(s)
            Param(s).set_param_int("FC_ENVELOPE", args.envelope)
            peaks = Peaks(tel)
            flow(tel, act, off, args.speed)
            summary[name] = peaks.stop()
            print(json.dumps({name: summary[name]}), flush=True)
            m.destroy()
        finally:
            sitl.terminate()
            sitl.wait(10)
    print(json.dumps({"envelope": args.envelope, "flows": summary}))


if __name__ == "__main__":
    main()
