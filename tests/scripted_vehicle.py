"""A PX4-like scripted vehicle on loopback for agent tests that drive the agent's own code against a peer whose
every value the test sets (tests/test_agent_host_loop.py, tests/test_agent_late_utc.py)."""

from __future__ import annotations

import threading
import time

from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.modes import MAIN_OFFBOARD


class ScriptedVehicle:
    """HEARTBEAT (armed, in ``custom_mode``) and SYSTEM_TIME at 5 Hz, LOCAL_POSITION_NED + ATTITUDE_QUATERNION at
    25 Hz of its own clock (``t_ms``, +40 ms a step) into an agent's udpin port; answers COMMAND_LONG (accepted) and
    PARAM_SET; records what it hears. ``utc`` False: SYSTEM_TIME carries time_unix_usec = 0 (an autopilot without
    GPS time: ArduPilot sends 0, PX4 sends no SYSTEM_TIME before its clock is past 2001). ``silent``: a cut link (its
    clock runs on, nothing is sent, what comes is dropped); the first step after it sends a heartbeat with the
    telemetry."""

    def __init__(self, port: int, sysid: int) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=1)
        self.custom_mode = MAIN_OFFBOARD << 16
        self.utc = True
        self.silent = False
        self.heard: list[str] = []
        self.t_ms = 1000
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            mav, now = self.conn.mav, time.monotonic()
            if self.silent:
                self.t_ms += 40
                next_hb = 0.0
                while self.conn.recv_match(blocking=False) is not None:
                    pass
                self._stop.wait(0.04)
                continue
            if now >= next_hb:
                next_hb = now + 0.2
                mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                   mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                   self.custom_mode, mavlink.MAV_STATE_ACTIVE)  # fmt: skip
                mav.system_time_send(int(time.time() * 1e6) if self.utc else 0, self.t_ms)  # the team clock's UTC
            self.t_ms += 40
            mav.local_position_ned_send(self.t_ms, 0.0, 0.0, -5.0, 0.0, 0.0, 0.0)
            mav.attitude_quaternion_send(self.t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            while (msg := self.conn.recv_match(blocking=False)) is not None:
                self.heard.append(msg.get_type())
                if msg.get_type() == "COMMAND_LONG":  # accepted, as PX4 accepts stream rates and modes
                    mav.command_ack_send(msg.command, mavlink.MAV_RESULT_ACCEPTED)
                elif msg.get_type() == "PARAM_SET":
                    mav.param_value_send(msg.param_id.encode(), msg.param_value, msg.param_type, 1, 0)
            self._stop.wait(0.04)

    def __enter__(self) -> ScriptedVehicle:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(5)
        self.conn.close()
