"""The recorded PX4 script (tests/data/reference/README.md, steps 1-6) flown against our SITL, and its figures.

One pymavlink client on the vehicle's API link (sysid 245 / compid 190, ``udpin``) runs the script's steps in
vehicle time (time_boot_ms), so the SITL may run faster than real time (``speed``). It records the same trace as the
reference (a row per LOCAL_POSITION_NED: vehicle time, phase, mode, armed, local x y z vx vy vz) and the same
events; :func:`measure` flies it on a fresh one-vehicle fleet and compares it with the real runs
(:mod:`.px4_figures`).

    from flycam_sitl.testing.fidelity import px4
    print(table(px4.measure("sih", speed=2.0)))
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.testing.fidelity.figure import Figure
from flycam_sitl.testing.fidelity.px4_figures import STEP_NORTH, TAKEOFF_ALT, WITHIN, compare
from flycam_sitl.testing.fidelity.reference import Event, Trace, px4_runs

NAN = math.nan
CLIENT_SYSID, CLIENT_COMPID = 245, 190
TAKEOFF_WAIT_S = 15.0
STREAM_BEFORE_MODE_S = 1.5
MODE_RETRY_S = 1.5
ARM_RETRY_S = 1.5
SETPOINT_PERIOD_S = 0.05  # 20 Hz
STEP_HOLD_S = 20.0
ORBIT_S = 30.0
ORBIT_RADIUS, ORBIT_SPEED = 10.0, 3.0
END_S = 1.0
TYPE_MASK_POSITION_YAW = 0x0DF8
PX4_OFFBOARD = 6  # custom main mode
FLIGHT_LIMIT_S = 400.0  # vehicle s: the whole script (the real runs took ~135 s)


class FlightFailed(RuntimeError):
    """The script could not go on (no answer, a refusal, a deadline); the message says what was last seen."""


@dataclass
class _Rows:
    wall: list[float] = field(default_factory=list)
    t: list[float] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    armed: list[bool] = field(default_factory=list)
    state: list[tuple[float, ...]] = field(default_factory=list)


class ScriptFlight:
    """The script's state machine over one pymavlink connection; :meth:`run` returns the trace."""

    def __init__(self, url: str, target_sysid: int, wall_timeout: float) -> None:
        self.conn: Any = mavutil.mavlink_connection(url, source_system=CLIENT_SYSID,
                                                    source_component=CLIENT_COMPID, dialect="common")  # fmt: skip
        self.sysid = target_sysid
        self.wall_timeout = wall_timeout
        self.wall0 = time.monotonic()
        self.rows = _Rows()
        self.events: list[Event] = []
        self.phase = "connect"
        self.mode = "?"
        self.armed = False
        self.custom_mode = -1
        self.landed_state: int | None = None
        self.t = NAN  # vehicle s (newest time_boot_ms)
        self.pos: tuple[float, float, float] | None = None
        self.home_alt = NAN
        self.next_heartbeat = 0.0  # wall

    # ------------------------------------------------------------------ plumbing
    def _wall(self) -> float:
        return time.monotonic() - self.wall0

    def log(self, text: str) -> None:
        self.events.append(Event(round(self._wall(), 3), self.phase, text))

    def start_phase(self, name: str) -> float:
        self.phase = name
        self.log(f"PHASE {name}")
        return self.t

    def close(self) -> None:
        self.conn.close()

    def command(self, cmd: int, *p: float) -> None:
        params = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(self.sysid, 1, cmd, 0, *params)

    def _status(self) -> str:
        return (f"phase {self.phase}, vehicle t {self.t:.2f} s, mode {self.mode}, armed {self.armed}, "
                f"position {self.pos}, landed_state {self.landed_state}")  # fmt: skip

    def pump(self, timeout: float = 0.02) -> list[Any]:
        """Read what arrived (up to ``timeout`` for the first message); heartbeats out; rows and events in."""
        if self._wall() > self.wall_timeout:
            raise FlightFailed(f"no end after {self.wall_timeout:.0f} s wall; {self._status()}")
        now = self._wall()
        if now >= self.next_heartbeat:
            self.next_heartbeat = now + 1.0
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        out = []
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        while m is not None:
            if m.get_srcSystem() == self.sysid:
                self._handle(m)
                out.append(m)
            m = self.conn.recv_match(blocking=False)
        return out

    def _handle(self, m: Any) -> None:
        kind = m.get_type()
        if hasattr(m, "time_boot_ms"):
            self.t = m.time_boot_ms / 1000.0
        if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
            mode = mavutil.interpret_px4_mode(m.base_mode, m.custom_mode)
            armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if mode != self.mode or armed != self.armed:
                self.log(f"HEARTBEAT mode {self.mode} -> {mode} armed={armed} custom_mode=0x{m.custom_mode:08x} "
                         f"system_status={m.system_status}")  # fmt: skip
            self.mode, self.armed, self.custom_mode = mode, armed, m.custom_mode
        elif kind == "LOCAL_POSITION_NED":
            self.pos = (m.x, m.y, m.z)
            r = self.rows
            r.wall.append(self._wall())
            r.t.append(self.t)
            r.phase.append(self.phase)
            r.mode.append(self.mode)
            r.armed.append(self.armed)
            r.state.append((m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif kind == "COMMAND_ACK":
            self.log(f"COMMAND_ACK cmd={m.command} result={m.result} progress={m.progress} "
                     f"rp2={m.result_param2}")  # fmt: skip
        elif kind == "EXTENDED_SYS_STATE" and m.landed_state != self.landed_state:
            self.log(f"EXTENDED_SYS_STATE landed_state {self.landed_state} -> {m.landed_state}")
            self.landed_state = m.landed_state
        elif kind == "HOME_POSITION":
            self.home_alt = m.altitude / 1000.0

    def until(self, pred: Any, what: str, vehicle_s: float = 120.0) -> None:
        """Pump until ``pred()``; FlightFailed after ``vehicle_s`` of vehicle time (or the wall deadline)."""
        start = self.t
        while not pred():
            self.pump()
            if math.isfinite(start) and self.t - start > vehicle_s:
                raise FlightFailed(f"{what}: not after {vehicle_s:.0f} s of vehicle time; {self._status()}")

    # ------------------------------------------------------------------ the script
    def run(self) -> Trace:
        self._connect()
        self._arm()
        z0 = self._takeoff()
        target = self._offboard(z0)
        self._step(target)
        self._orbit()
        self._rtl()
        return self.trace()

    def _connect(self) -> None:
        self.log(f"connecting {self.conn.address if hasattr(self.conn, 'address') else ''}".strip())
        start = self._wall()
        while self.mode == "?":
            self.pump(0.1)
            if self._wall() - start > 60.0:
                raise FlightFailed(f"no HEARTBEAT from sysid {self.sysid} after 60 s")
        for msg_id, hz in ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0),
                           (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
                           (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0)):  # fmt: skip
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        asked = -math.inf
        start = self._wall()
        while not (math.isfinite(self.home_alt) and self.pos is not None):
            if self._wall() - asked >= 1.0:
                asked = self._wall()
                self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            self.pump()
            if self._wall() - start > 60.0:
                raise FlightFailed(f"no HOME_POSITION and LOCAL_POSITION_NED after 60 s; {self._status()}")
        self.log(f"home AMSL {self.home_alt:.2f} m")

    def _arm(self) -> None:
        self.start_phase("arm")
        sent = -math.inf
        accepted = False
        start = self._wall()
        while not accepted:
            if self._wall() - sent >= ARM_RETRY_S:
                sent = self._wall()
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            for m in self.pump():
                if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    accepted = m.result == mavlink.MAV_RESULT_ACCEPTED
            if self._wall() - start > 60.0:
                raise FlightFailed(f"arming not accepted after 60 s; {self._status()}")

    def _takeoff(self) -> float:
        t0 = self.start_phase("takeoff")
        assert self.pos is not None
        z0 = self.pos[2]
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, 0.0, 0.0, NAN, NAN, NAN, self.home_alt + TAKEOFF_ALT)
        self.until(lambda: self.t - t0 >= TAKEOFF_WAIT_S, "takeoff wait")
        return z0

    def _send_setpoint(self, target: tuple[float, float, float]) -> None:
        boot_ms = int(self.t * 1000) & 0xFFFFFFFF
        self.conn.mav.set_position_target_local_ned_send(boot_ms, self.sysid, 1, mavlink.MAV_FRAME_LOCAL_NED,
                                                         TYPE_MASK_POSITION_YAW, *target, 0, 0, 0, 0, 0, 0, 0.0,
                                                         0.0)  # fmt: skip

    def _streaming(self, target: tuple[float, float, float], pred: Any, what: str, vehicle_s: float) -> None:
        last = -math.inf
        start = self.t
        while not pred():
            if self.t - last >= SETPOINT_PERIOD_S:
                last = self.t
                self._send_setpoint(target)
            self.pump(0.01)
            if self.t - start > vehicle_s:
                raise FlightFailed(f"{what}: not after {vehicle_s:.0f} s of vehicle time; {self._status()}")

    def _offboard(self, z0: float) -> tuple[float, float, float]:
        t0 = self.start_phase("offboard_request")
        assert self.pos is not None
        target = (self.pos[0] + STEP_NORTH, self.pos[1], z0 - TAKEOFF_ALT)
        self.log(f"step target local {target} from {self.pos}")
        asked = [-math.inf]

        def offboard_seen() -> bool:
            if self.t - t0 >= STREAM_BEFORE_MODE_S and self.t - asked[0] >= MODE_RETRY_S and self.mode != "OFFBOARD":
                asked[0] = self.t
                self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_OFFBOARD)
            return self.mode == "OFFBOARD"

        self._streaming(target, offboard_seen, "OFFBOARD in HEARTBEAT", 30.0)
        return target

    def _step(self, target: tuple[float, float, float]) -> None:
        self.start_phase("step")
        reached = [NAN]

        def done() -> bool:
            if math.isnan(reached[0]) and self.pos is not None and math.dist(self.pos, target) < WITHIN:
                reached[0] = self.t
                self.log("within 1 m")
            return not math.isnan(reached[0]) and self.t - reached[0] >= STEP_HOLD_S

        self._streaming(target, done, "step within 1 m and 20 s", 90.0)

    def _orbit(self) -> None:
        t0 = self.start_phase("orbit")
        self.command(mavlink.MAV_CMD_DO_ORBIT, ORBIT_RADIUS, ORBIT_SPEED, NAN, NAN, NAN, NAN, NAN)
        self.until(lambda: self.t - t0 >= ORBIT_S, "orbit")

    def _rtl(self) -> None:
        t0 = self.start_phase("rtl")
        self.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        self.until(lambda: self.t - t0 > 2.0 and not self.armed, "disarm after RTL", FLIGHT_LIMIT_S)
        self.log(f"disarmed {self.t - t0:.2f} s (vehicle time) after RTL")
        t1 = self.start_phase("end")
        self.until(lambda: self.t - t1 >= END_S, "end")

    def trace(self, name: str = "ours") -> Trace:
        r = self.rows
        s = np.array(r.state, dtype=float).reshape(-1, 6)
        return Trace(wall=np.array(r.wall), t=np.array(r.t), phase=np.array(r.phase), mode=np.array(r.mode),
                     armed=np.array(r.armed, dtype=bool), pos=s[:, :3], vel=s[:, 3:], events=list(self.events),
                     name=name)  # fmt: skip


def fly(noise: str = "none", speed: float = 2.0, *, log_dir: Path | None = None, **sitl_options: Any) -> Trace:
    """Fly the script on a fresh one-vehicle PX4 fleet (estimate noise ``none`` = the default, or ``sih``)."""
    from flycam_sitl.adapters.config.world import NoisePreset, WorldSpec
    from flycam_sitl.testing.fleet import SitlFleet

    world = WorldSpec(noise=NoisePreset.parse(noise))
    with SitlFleet(vehicles=1, speed=speed, autopilot="px4", log_dir=log_dir, world=world, **sitl_options) as fleet:
        flight = ScriptFlight(f"udpin:127.0.0.1:{fleet.api_port(0)}", fleet.sysid(0),
                              wall_timeout=120.0 + 2.0 * FLIGHT_LIMIT_S / min(speed, 1.0))  # fmt: skip
        try:
            trace = flight.run()
        finally:
            flight.close()
    trace.name = f"ours ({noise}, speed {speed:g})"
    return trace


def measure(noise: str = "none", speed: float = 2.0, **options: Any) -> list[Figure]:
    """The figures of the real PX4 runs against one flight of ours (:func:`fly`)."""
    return compare(px4_runs(), fly(noise, speed, **options))
