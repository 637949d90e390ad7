"""A plain-pymavlink ground station on vehicles' own GCS links (udpout; a vehicle answers the address we send from),
for tests that start ``flycam-sitl sitl`` as a process: a thread sends a GCS HEARTBEAT every 0.5 s (which keeps us
a remote of the link) and keeps every autopilot's newest flight mode; subclasses see every message in ``on_message``.
"""

from __future__ import annotations

import threading
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

# PX4 custom_mode values (main mode << 16 | sub mode << 24) the agent tests watch for
OFFBOARD = 6 << 16
RTL = (4 << 16) | (5 << 24)  # PX4's offboard-loss failsafe without RC (COM_OBL_RC_ACT 0 falls back to Return)


class ModeWatch:
    """Listen on each of ``ports`` (vehicles' GCS-link sockets) as system ``source_system``; ``modes[sysid]`` is
    each autopilot's newest HEARTBEAT custom_mode. ``close()`` stops the thread and the links."""

    def __init__(self, ports: list[int], source_system: int = 254) -> None:
        self.conns = [mavutil.mavlink_connection(f"udpout:127.0.0.1:{p}", source_system=source_system) for p in ports]
        self.modes: dict[int, int] = {}
        self.lock = threading.Lock()  # held while sending: subclasses send from the test's thread too
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def on_message(self, msg: mavlink.MAVLink_message) -> None:
        """Every message from an autopilot (component 1); the base keeps HEARTBEAT's custom_mode."""
        if msg.get_type() == "HEARTBEAT":
            self.modes[msg.get_srcSystem()] = int(msg.custom_mode)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop:
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.5
                with self.lock:
                    for c in self.conns:
                        c.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            idle = True
            for c in self.conns:
                msg = c.recv_match(blocking=False)
                while msg is not None:
                    idle = False
                    if msg.get_srcComponent() == 1:
                        self.on_message(msg)
                    msg = c.recv_match(blocking=False)
            if idle:
                time.sleep(0.01)

    def close(self) -> None:
        self._stop = True
        self._t.join(2)
        for c in self.conns:
            c.close()
