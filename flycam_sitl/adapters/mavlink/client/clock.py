"""A continuous estimate of a vehicle's clock from the time stamps (time_boot_ms) of its telemetry.

``update(t_vehicle, t_wall)`` for each received stamp; ``now(t_wall)`` interpolates with the measured rate of the
vehicle clock relative to wall time (1 in real time, K in a SITL at ``--speed K``), never runs backwards, and
never extrapolates more than ``max_extrapolation_s`` of wall time past the last stamp (a silent link freezes it).

A stamp that jumps back by more than BOOT_BACK_S (a vehicle reboot, a restarted SITL: time_boot_ms restarts) resets
the rate estimate and *continues* the clock: ``offset`` grows by the time the old boot would have reached at the new
stamp's arrival (last old stamp + rate x the wall seconds since it) minus the new stamp, so ``now()`` and
``continued(stamp)`` never go back across reboots (off by the wall-clock jitter of that one arrival x the rate:
a few ms of vehicle time). ``to_boot`` turns a continued time back into the current boot's time (what a setpoint's
time_boot_ms carries).

The team clock: once ``sync`` got a SYSTEM_TIME sample with a UTC (:mod:`.timebase`), ``continued``, ``now`` and
``to_boot`` are on UTC as the autopilot reports it (``team``: the fit of UTC against this boot), the one clock all
vehicles of a team share (docs/agent.md "Time"); until then, and across a reboot until the new boot's first
sample, on the continued boot clock. Each move onto a (new) fit counts in ``switches``; ``jump_s`` says how far the
last one moved the clock at the newest stamp (~1.8e9 s when the UTC comes after stamps on the boot clock: a vehicle
whose GPS time came late; a few ms after a reboot, the continued clock being on the old fit) and ``moved_s`` sums
them: whoever keeps times of this clock (an agent's waits) moves them by what ``moved_s`` grew since.
"""

from __future__ import annotations

from collections import deque

from flycam_sitl.adapters.mavlink.client.timebase import TimeBase

BOOT_BACK_S = 1.0  # a stamp this much older than the newest one: the vehicle's boot time restarted


class VehicleClock:
    def __init__(self, window_s: float = 1.0, max_extrapolation_s: float = 0.25) -> None:
        self.window_s = window_s
        self.max_extrapolation_s = max_extrapolation_s
        self._pts: deque[tuple[float, float]] = deque()
        self.rate = 1.0
        self._last_out = 0.0
        self.resets = 0
        self.offset = 0.0  # s added to the current boot's stamps to continue the clock across reboots
        self.team = TimeBase()  # UTC against this boot (SYSTEM_TIME); valid: every time here is UTC
        self.switches = 0  # moves onto a (new) team fit: the first SYSTEM_TIME with a UTC of each boot
        self.jump_s = 0.0  # how far the last switch moved the clock (at the newest stamp), s
        self.moved_s = 0.0  # the sum of the switches' jumps, s

    @property
    def valid(self) -> bool:
        return bool(self._pts)

    @property
    def last_stamp(self) -> float:
        return self._pts[-1][0] if self._pts else 0.0

    @property
    def last_wall(self) -> float:
        return self._pts[-1][1] if self._pts else 0.0

    def update(self, t_vehicle: float, t_wall: float) -> None:
        pts = self._pts
        if pts and t_vehicle < pts[-1][0] - BOOT_BACK_S:  # the vehicle restarted: continue the clock
            t_old, w_old = pts[-1]
            self.offset = self.continued(t_old) + self.rate * max(t_wall - w_old, 0.0) - t_vehicle
            self.team.reset()  # the new boot's UTC fit starts with its first SYSTEM_TIME
            pts.clear()
            self.resets += 1
        if pts and t_vehicle <= pts[-1][0]:
            return  # several messages share a stamp: keep the first arrival
        pts.append((t_vehicle, t_wall))
        while len(pts) > 2 and pts[-1][1] - pts[0][1] > self.window_s:
            pts.popleft()
        if len(pts) >= 2:
            dw = pts[-1][1] - pts[0][1]
            dv = pts[-1][0] - pts[0][0]
            if dw > 0.05 and dv > 0:
                self.rate = dv / dw

    def sync(self, boot_s: float, utc_s: float) -> bool:
        """A SYSTEM_TIME sample (its boot time and its UTC, s); False: no UTC in it."""
        if self._pts and boot_s < self._pts[-1][0] - BOOT_BACK_S:
            return False  # a sample of the new boot before its first stamp reached update(): wait for that
        before = self.continued(self.last_stamp) if self._pts and not self.team.valid else None
        if not self.team.add(boot_s, utc_s):
            return False
        if before is not None:  # the clock moved from the continued boot clock onto the fit
            self.jump_s = self.continued(self.last_stamp) - before
            self.moved_s += self.jump_s
            self.switches += 1
        return True

    def system_time(self, time_boot_ms: int, time_unix_usec: int, t_wall: float) -> bool:
        """A SYSTEM_TIME message: its boot stamp (arrived at ``t_wall``) and the UTC of that instant; False: no UTC
        in it (the ms truncated, as PX4's: timebase.py)."""
        boot = time_boot_ms / 1000.0
        self.update(boot, t_wall)
        return self.sync(boot, time_unix_usec * 1e-6)

    def continued(self, stamp: float) -> float:
        """A stamp of the current boot on the team clock (UTC) if synced, else on the clock continued across
        reboots."""
        if self.team.valid:
            return self.team.to_utc(stamp)
        return stamp + self.offset

    def to_boot(self, t: float) -> float:
        """A continued (or team) time as a stamp of the current boot."""
        if self.team.valid:
            return self.team.to_boot(t)
        return t - self.offset

    def now(self, t_wall: float) -> float:
        """The continued vehicle time at ``t_wall``."""
        if not self._pts:
            return 0.0
        t_v, w = self._pts[-1]
        ahead = min(max(t_wall - w, 0.0), self.max_extrapolation_s)
        out = max(self.continued(t_v) + self.rate * ahead, self._last_out)
        self._last_out = out
        return out
