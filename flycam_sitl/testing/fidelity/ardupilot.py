"""The recorded ArduCopter flight (tests/data/reference/ardupilot/) flown against our SITL, figure by figure.

:func:`fly` starts ``flycam-sitl sitl --autopilot ardupilot`` (one vehicle, free loopback ports), listens on the GCS
port as the real script listened on the port of ArduCopter's ``--serial0 udpclient`` and flies the same script with
pymavlink: ask for streams, GUIDED, ARM (retried while PreArm refuses), NAV_TAKEOFF 10 m and 15 s, a position-only
SET_POSITION_TARGET_LOCAL_NED 40 m north re-sent at 1 Hz for 20 s, RTL until disarmed. It records the reference's
trace (reference.py, the one format of both autopilots), with one difference: the client clock ``t`` is an estimate
of vehicle time (the last LOCAL_POSITION_NED's time_boot_ms plus the wall time since, times the requested speed), so
that a SITL run faster or slower than real time gives the same figures. :func:`measure` compares every figure with
the real run's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flycam_sitl.adapters.config.world import NoisePreset, WorldSpec
from flycam_sitl.adapters.mavlink.copter_modes import CopterMode, copter_mode_name
from flycam_sitl.testing.fidelity.ardupilot_figures import STEP_NORTH, figures, phase_rms
from flycam_sitl.testing.fidelity.figure import Figure
from flycam_sitl.testing.fidelity.reference import Event, Trace, ardupilot_runs, from_rows
from flycam_sitl.testing.fleet import SitlFleet

TAKEOFF_ALT = 10.0  # m
TAKEOFF_WAIT = 15.0  # s (vehicle time)
STEP_TIME = 20.0  # s
STEP_RESEND = 1.0  # s
STEP_MASK = 0x0DF8  # 3576: position only (the recorded script's)
RTL_TIMEOUT = 150.0  # s of vehicle time for RTL to land and disarm
END_ROWS = 10  # rows recorded after the disarm
#: N per m/s: the airframe drag of the comparison, fitted. The reference flew ArduPilot SITL's own ``quad`` frame;
#: the x500's linear 2 N per m/s (matched to PX4 SIH) caps the speed at 5.7 m/s at ArduCopter's ANGLE_MAX 30 deg of
#: tilt, below the real 7.7 m/s. 1.4 N per m/s is the linear drag at which our airframe reproduces the real 40 m
#: step (peak, overshoot, settling): docs/fidelity.md.
QUAD_DRAG = 1.4
#: wall-clock deadlines: this many times the vehicle time the step needs at the requested speed
WALL_MARGIN = 20.0
#: figures outside their box, each with the bounds our flight stays in and its reason in docs/fidelity.md (none:
#: every judged figure is boxed)
KNOWN_OUT: dict[tuple[str, str], tuple[float, float]] = {}


class ScriptError(RuntimeError):
    """The script could not go on (what it waited for, and what it saw last)."""


class Script:
    """The recorded pymavlink script against one vehicle, recording rows and events."""

    def __init__(self, conn: mavutil.mavfile, speed: float) -> None:
        self.conn = conn
        self.speed = speed
        self.phase = "connect"
        self.sysid = 0
        self.rows: list[dict[str, str]] = []
        self.events: list[Event] = []
        self.mode = "UNKNOWN"
        self.armed = False
        self.base_mode = -1
        self.t_boot = math.nan  # vehicle s of the last LOCAL_POSITION_NED
        self._t_wall0 = time.monotonic()
        self._sync: tuple[float, float] | None = None  # (wall, vehicle s) of the last LOCAL_POSITION_NED
        self.acks: dict[int, int] = {}
        self.last_pos = (0.0, 0.0, 0.0)

    # ----------------------------------------------------------- clocks and log
    def now(self) -> float:
        """Client clock: vehicle time estimated from the last position's stamp (wall time x speed before one)."""
        w = time.monotonic()
        if self._sync is None:
            return (w - self._t_wall0) * self.speed
        return self._sync[1] + (w - self._sync[0]) * self.speed

    def log(self, text: str) -> None:
        self.events.append(Event(self.now(), self.phase, text))

    def start_phase(self, name: str) -> None:
        self.phase = name
        self.log(f"PHASE {name}")

    # ----------------------------------------------------------- receiving
    def pump(self, wait: float = 0.02) -> None:
        msg = self.conn.recv_match(blocking=True, timeout=wait)
        while msg is not None:
            self._handle(msg)
            msg = self.conn.recv_match(blocking=False)

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
            self.sysid = msg.get_srcSystem()
            mode = copter_mode_name(int(msg.custom_mode))
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if (mode, armed, int(msg.base_mode)) != (self.mode, self.armed, self.base_mode):
                self.mode, self.armed, self.base_mode = mode, armed, int(msg.base_mode)
                self.log(f"HEARTBEAT mode={mode} armed={armed} base_mode={msg.base_mode} "
                         f"system_status={msg.system_status}")  # fmt: skip
        elif kind == "COMMAND_ACK":
            self.acks[int(msg.command)] = int(msg.result)
            self.log(f"COMMAND_ACK command={msg.command} result={msg.result}")
        elif kind == "STATUSTEXT":
            self.log(f"STATUSTEXT sev={msg.severity} {msg.text!r}")
        elif kind == "LOCAL_POSITION_NED":
            self.t_boot = msg.time_boot_ms * 1e-3
            self._sync = (time.monotonic(), self.t_boot)
            self.last_pos = (msg.x, msg.y, msg.z)
            self.rows.append({"t": f"{self.now():.3f}", "t_boot": f"{self.t_boot:.3f}", "phase": self.phase,
                              "x": f"{msg.x:.3f}", "y": f"{msg.y:.3f}", "z": f"{msg.z:.3f}", "vx": f"{msg.vx:.3f}",
                              "vy": f"{msg.vy:.3f}", "vz": f"{msg.vz:.3f}", "mode": self.mode,
                              "armed": str(int(self.armed))})  # fmt: skip

    def until(self, pred: Callable[..., bool], vehicle_s: float, what: str) -> None:
        """Pump until pred(): an error once ``vehicle_s`` (+ 2) s of vehicle time have passed without it, or, should
        the vehicle clock stall, after WALL_MARGIN x that at the requested speed (at least 60 s of wall time)."""
        t0 = self.t_boot
        deadline = time.monotonic() + max(60.0, WALL_MARGIN * (vehicle_s + 2.0) / self.speed)
        while not pred():
            late = math.isfinite(t0) and self.t_boot > t0 + vehicle_s + 2.0
            if late or time.monotonic() > deadline:
                raise ScriptError(f"{what}: not within {vehicle_s:g} s (phase {self.phase}, mode {self.mode}, armed "
                                  f"{self.armed}, last position {self.last_pos}, t_boot {self.t_boot})")  # fmt: skip
            self.pump()

    def wait_vehicle(self, seconds: float, every: Callable[[], None] | None = None, period: float = 1.0) -> None:
        """Wait ``seconds`` of vehicle time (by LOCAL_POSITION_NED stamps), calling ``every`` each ``period``."""
        t0 = self.t_boot
        nxt = t0 + period

        def done() -> bool:
            nonlocal nxt
            if every is not None and self.t_boot >= nxt:
                nxt += period
                every()
            return self.t_boot >= t0 + seconds

        self.until(done, seconds, f"{seconds:g} s of vehicle time")

    # ----------------------------------------------------------- the script
    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(cmd, None)
        self.conn.mav.command_long_send(self.sysid, 1, cmd, 0, *p)

    def set_mode(self, mode: CopterMode) -> None:
        self.conn.mav.set_mode_send(self.sysid, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.value)

    def run(self) -> None:
        self.until(lambda: self.sysid != 0, 30.0, "HEARTBEAT")
        self.log(f"connected sysid={self.sysid}")
        self.start_phase("streams")
        self.conn.mav.request_data_stream_send(self.sysid, 1, mavlink.MAV_DATA_STREAM_ALL, 10, 1)
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000)
        self.until(lambda: len(self.rows) > 0, 60.0, "LOCAL_POSITION_NED")
        self.log("LOCAL_POSITION_NED streaming")
        self.start_phase("guided")
        self.set_mode(CopterMode.GUIDED)
        self.until(lambda: self.mode == "GUIDED", 5.0, "GUIDED")
        self.start_phase("arm")
        tries = 0
        while not self.armed:
            tries += 1
            if tries > 120:
                raise ScriptError("ARM refused 120 times")
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            retry_at = self.t_boot + 1.0
            self.until(lambda at=retry_at: self.armed or self.t_boot >= at, 2.0, "ARM")
        self.log(f"armed=True after {tries} ARM commands")
        self.start_phase("takeoff")
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, TAKEOFF_ALT)
        self.until(lambda: mavlink.MAV_CMD_NAV_TAKEOFF in self.acks, 3.0, "NAV_TAKEOFF ack")
        self.log(f"NAV_TAKEOFF {TAKEOFF_ALT} m ack={self.acks[mavlink.MAV_CMD_NAV_TAKEOFF]}")
        self.wait_vehicle(TAKEOFF_WAIT)
        self.start_phase("step")
        x, y, z = self.last_pos
        goal = (x + STEP_NORTH, y, -TAKEOFF_ALT)
        self.log(f"STEP target x={goal[0]:.2f} y={goal[1]:.2f} z={goal[2]:.2f} (from x={x:.2f} y={y:.2f} z={z:.2f})")

        def send() -> None:
            self.conn.mav.set_position_target_local_ned_send(
                int(self.t_boot * 1e3), self.sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, STEP_MASK, *goal,
                0, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip

        send()
        self.wait_vehicle(STEP_TIME, send, STEP_RESEND)
        self.start_phase("rtl")
        self.set_mode(CopterMode.RTL)
        self.until(lambda: self.mode == "RTL", 5.0, "RTL")
        self.log("RTL entered=True")
        self.until(lambda: not self.armed, RTL_TIMEOUT, "disarm after RTL")
        self.start_phase("end")
        n = len(self.rows)
        self.until(lambda: len(self.rows) >= n + END_ROWS, 2.0, "rows after the disarm")
        self.log(f"disarmed=True mode={self.mode}")

    def trace(self, name: str = "ours") -> Trace:
        return from_rows(self.rows, self.events, name=name)


def fly(noise: str = "none", speed: float = 2.0, out_dir: Path | None = None, drag: float = QUAD_DRAG) -> Trace:
    """Fly the recorded script against one ``--autopilot ardupilot`` vehicle (default airframe, ``drag`` N per m/s);
    ``out_dir``: write the trace there."""
    world = WorldSpec(noise=NoisePreset.parse(noise), drag=drag)
    with SitlFleet(vehicles=1, speed=speed, autopilot="ardupilot", world=world) as fleet:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{fleet.gcs_port}", source_system=255,
                                          source_component=190, dialect="ardupilotmega")  # fmt: skip
        script = Script(conn, speed)
        try:
            script.run()
        finally:
            conn.close()
            if out_dir is not None:
                script.trace().save(out_dir, f"ours_{noise}")
    return script.trace()


def compare(ours: Trace, real: list[Trace]) -> list[Figure]:
    """Every figure of ours against the real runs, and the RMS position difference per phase (info)."""
    per_run = [figures(r) for r in real]
    out = []
    for i, f in enumerate(figures(ours)):
        out.append(Figure(f.phase, f.name, f.unit, tuple(fr[i].value for fr in per_run), f.value,
                          f.tolerance))  # type: ignore[arg-type]  # fmt: skip
    for phase in ("takeoff", "step", "rtl"):
        rms = float(np.mean([phase_rms(ours, r, phase) for r in real]))
        out.append(Figure(phase, "RMS position vs real", "m", (0.0,), rms, "info"))
    return out


def measure(noise: str = "none", speed: float = 2.0, out_dir: Path | None = None) -> list[Figure]:
    """Fly the ArduCopter script on the SITL (``noise``: the ``--noise`` preset) and compare with the real run."""
    return compare(fly(noise, speed, out_dir), ardupilot_runs())
