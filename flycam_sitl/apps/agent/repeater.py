"""The setpoint repeater: a thread of its own that keeps every flying agent's setpoint stream going while its law is
late (a starved host, a long GIL hold), so an autopilot's setpoint-loss timer (PX4 COM_OF_LOSS_T 1 s, ArduCopter
GUID_TIMEOUT 3 s) never fires because the agent host stalled.

Every ``period_s`` of wall time it looks at each registered link's :class:`SetpointStream`: a stream whose last
setpoint on the wire is ``repeat_s`` old gets one more -- the law's last setpoint as it was for AS_IS_S after the
law's last one (the vehicle flies on as the law asked, as an autopilot does with a late stream until its loss
timeout), then a position hold where that setpoint would have taken the vehicle (its position when the law sent it
+ the commanded velocity x AS_IS_S; velocity and acceleration zero: the autopilot brakes and holds), and after MAX_S
nothing: an agent whose law is gone that long is treated as dead and the autopilot's failsafe takes over, as it
would without a repeater. A repeat is due after ``repeat_s`` of wall time x the link's measured clock rate, or of
wall time alone where that is less than real time (1 on a real vehicle; K for a SITL at --speed K; a SITL that cannot
keep up counts wall time, as its --failsafe-clock wall timer does); AS_IS_S and MAX_S are vehicle seconds (wall x
the rate: a slow SITL is no late law, its stream is repeated as it was).
A stream stops being repeated when the
agent hands the vehicle over (control.set_mode to anything but OFFBOARD) or closes the link. Costs one wake-up
every ``period_s`` per process and a comparison per link; it sends nothing while the law keeps up.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time

import numpy as np

from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.client.setpoint_stream import Fields

log = logging.getLogger("flycam_sitl.agent.repeater")

AS_IS_S = 1.0  # vehicle s after the law's last setpoint during which it is repeated unchanged (PX4: COM_OF_LOSS_T)
MAX_S = 5.0  # vehicle s after the law's last setpoint after which nothing is repeated (the failsafe may act)
RATE_LIMITS = (0.05, 20.0)  # the clock rate used (vehicle s per wall s), clipped to this


def hold_fields(f: Fields, at_x: np.ndarray) -> Fields:
    """A position hold where the setpoint ``f`` would take the vehicle (at ``at_x`` when it was sent) in AS_IS_S."""
    t_boot_ms, mask, x, v, _a, yaw, _rate = f
    if mask & control.TYPE_MASK_POSITION_IGNORE:  # velocity setpoint: from the vehicle, at the commanded velocity
        target = at_x + v * AS_IS_S
    else:
        target = x + v * AS_IS_S
    return (t_boot_ms, control.TYPE_MASK_POSITION_YAW, target, np.zeros(3), np.zeros(3), yaw, 0.0)


class SetpointRepeater:
    """One per process (:meth:`shared`); agents :meth:`add` their link once they stream, :meth:`remove` it after."""

    _shared: SetpointRepeater | None = None
    _shared_lock = threading.Lock()

    def __init__(self, period_s: float = 0.05) -> None:
        self.period_s = period_s
        self._links: dict[int, tuple[VehicleLink, float]] = {}  # id(link) -> (link, repeat_s)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="setpoint-repeater", daemon=True)
        self._thread.start()

    @classmethod
    def shared(cls) -> SetpointRepeater:
        with cls._shared_lock:
            if cls._shared is None:
                cls._shared = SetpointRepeater()
            return cls._shared

    def add(self, link: VehicleLink, repeat_s: float) -> None:
        with self._lock:
            self._links[id(link)] = (link, repeat_s)

    def remove(self, link: VehicleLink) -> None:
        with self._lock:
            self._links.pop(id(link), None)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            with self._lock:
                links = list(self._links.values())
            for link, repeat_s in links:
                try:
                    self.repeat(link, repeat_s, time.monotonic())
                except OSError as exc:  # a closed or failing socket: the agent's own loop reports it
                    log.debug("repeat failed: %s", exc)

    @staticmethod
    def repeat(link: VehicleLink, repeat_s: float, now: float) -> bool:
        """Resend on ``link`` if its stream is due (see the module); True if it sent."""
        s = link.stream
        rate = min(max(link.clock.rate, RATE_LIMITS[0]), RATE_LIMITS[1])
        with s.lock:
            if s.fields is None or link.sysid is None or (now - s.sent_wall) * max(rate, 1.0) < repeat_s:
                return False
            since = (now - s.law_wall) * rate
            if since > MAX_S:
                return False
            control.send_fields(link, s.fields if since <= AS_IS_S else hold_fields(s.fields, s.at_x))
            s.sent(now)
            return True


def repeated(link: VehicleLink, repeat_s: float, agent_id: int) -> contextlib.ExitStack:
    """The process's repeater serving ``link`` until the returned stack is closed (then the stream's summary is
    logged); ``repeat_s`` 0: no repeater."""
    stack = contextlib.ExitStack()
    stack.callback(lambda: log.info("agent %d: setpoint stream: %s", agent_id, link.stream.summary()))
    if repeat_s > 0.0:
        rep = SetpointRepeater.shared()
        rep.add(link, repeat_s)
        stack.callback(rep.remove, link)
    return stack
