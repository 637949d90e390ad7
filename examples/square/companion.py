"""A small companion script, as a user would write it with pymavlink: arm, take off, fly a square in OFFBOARD with
position setpoints, land, and exit 0 once the vehicle is disarmed on the ground (1 on any failure).

    python examples/square/companion.py --connect udpin:127.0.0.1:14540 --altitude 5 --side 10

It speaks only MAVLink and knows nothing of flycam-sitl: the same script flies PX4 SITL or a real PX4.
examples/square/test_companion.py tests it against the simulator with the flycam_sitl.testing fixtures.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

POSITION_ONLY = 0b0000_1101_1111_1000  # SET_POSITION_TARGET_LOCAL_NED type_mask: x, y, z and yaw
OFFBOARD = 6  # PX4 main mode
AUTO, LOITER = 4, 3  # PX4 main mode AUTO, sub mode LOITER: Hold (where PX4 goes once a take-off is complete)
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class Companion:
    def __init__(self, url: str) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=191)
        self.pos = (math.nan, math.nan, math.nan)
        self.armed = False
        self.main_mode = 0
        self.sub_mode = 0
        self.t = 0.0  # the vehicle's time (time_boot_ms of its LOCAL_POSITION_NED), s
        self.setpoint: tuple[float, float, float] | None = None
        self.next_setpoint = 0.0

    def pump(self, seconds: float = 0.02) -> None:
        """Read what arrived for ``seconds``, streaming the current setpoint at 20 Hz meanwhile."""
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if self.setpoint is not None and now >= self.next_setpoint:
                self.next_setpoint = now + 0.05
                self.conn.mav.set_position_target_local_ned_send(0, self.conn.target_system, 1,
                                                                 mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY,
                                                                 *self.setpoint, 0, 0, 0, 0, 0, 0, 0, 0)
            m = self.conn.recv_match(blocking=True, timeout=0.01)
            if m is not None and m.get_srcSystem() == self.conn.target_system:
                if m.get_type() == "LOCAL_POSITION_NED":
                    self.pos = (m.x, m.y, m.z)
                    self.t = m.time_boot_ms / 1000.0
                elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    self.armed = bool(m.base_mode & ARMED)
                    self.main_mode = (m.custom_mode >> 16) & 0xFF
                    self.sub_mode = (m.custom_mode >> 24) & 0xFF
            if now >= end:
                return

    def until(self, what: str, cond, timeout: float) -> None:  # noqa: ANN001 - a callable
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise SystemExit(f"companion: timed out waiting for {what} (position {self.pos})")
            self.pump()
        print(f"companion: {what}", flush=True)

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(20):  # 10 s: a loaded machine answers late
            self.conn.mav.command_long_send(self.conn.target_system, 1, cmd, 0, *p)
            ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            if ack is not None and ack.command == cmd:
                if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                    raise SystemExit(f"companion: command {cmd} refused ({ack.result})")
                return
        raise SystemExit(f"companion: no answer to command {cmd}")

    def near(self, x: float, y: float, z: float, tol: float = 0.4) -> bool:
        return math.dist(self.pos, (x, y, z)) < tol


def fly(url: str, altitude: float, side: float) -> None:
    c = Companion(url)
    if c.conn.wait_heartbeat(timeout=30) is None:
        raise SystemExit("companion: no heartbeat")
    c.until("a position", lambda: math.isfinite(c.pos[0]), 20)
    x0, y0, _ = c.pos
    c.conn.mav.param_set_send(c.conn.target_system, 1, b"MIS_TAKEOFF_ALT", altitude, mavlink.MAV_PARAM_TYPE_REAL32)
    c.pump(0.3)
    c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    c.until(f"take-off to {altitude:g} m", lambda: abs(-c.pos[2] - altitude) < 0.3, 60)
    c.until("take-off complete (Hold)", lambda: (c.main_mode, c.sub_mode) == (AUTO, LOITER), 30)
    c.setpoint = (x0, y0, -altitude)  # stream for > 1 s before asking for OFFBOARD (PX4 refuses it otherwise)
    t_stream = c.t
    c.until("1.5 s of setpoints", lambda: c.t - t_stream >= 1.5, 30)  # of the vehicle's time: a SITL may run fast
    c.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ARMED, OFFBOARD, 0)
    c.until("OFFBOARD", lambda: c.main_mode == OFFBOARD, 10)
    for i, (dx, dy) in enumerate([(side, 0.0), (side, side), (0.0, side), (0.0, 0.0)], start=1):
        c.setpoint = (x0 + dx, y0 + dy, -altitude)
        c.until(f"corner {i}", lambda: c.near(*c.setpoint), 60)  # type: ignore[misc]
    c.command(mavlink.MAV_CMD_NAV_LAND)
    c.until("landed and disarmed", lambda: not c.armed, 90)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--connect", default="udpin:127.0.0.1:14540", help="MAVLink URL of the autopilot")
    p.add_argument("--altitude", type=float, default=5.0, help="flight altitude above home (m)")
    p.add_argument("--side", type=float, default=10.0, help="side of the square (m)")
    args = p.parse_args(argv)
    fly(args.connect, args.altitude, args.side)
    return 0


if __name__ == "__main__":
    sys.exit(main())
