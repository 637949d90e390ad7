"""fly's SITL fleet across restarts (``fly --restart-sitl``): the running :class:`FleetProcess`, and a dead one
started again on the same ports, as a power cycle of every autopilot at once.

A restarted fleet boots every vehicle again, disarmed on the ground at its spawn point (time_boot_ms from 0, the
parameters at their defaults, a new estimator origin), as real autopilots do after a crash of their host. The team's
clock goes on as a GPS clock would while the vehicles are down: the new fleet joins it (``FleetConfig.utc_resume``:
the UTC of the last truth sample, the wall time it was read and the pace the fleet last ran at), so its sim t = 0 is
the old fleet's last instant plus the outage at that pace, as the agents' and the target's clocks continue across a
reboot
(adapters/mavlink/client/clock.py); the fleet prints the UTC of its sim t = 0 when its loop starts, and
:meth:`truth` gives fly the sim time of the whole run (no samples during the outage). Its tlogs are appended to.
The agents see their vehicle reboot, arm it again, take off and fly back to their slots.

A fleet that dies more than RESTART_LIMIT times within RESTART_WINDOW_S of wall time is crash-looping: fly stops
restarting it and the run ends FAILED."""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING

import numpy as np

from flycam_sitl.apps.mission_run.fleet_start import PortsTaken, start_fleet

if TYPE_CHECKING:
    import subprocess

    from flycam_sitl.apps.sitl import FleetConfig, FleetProcess

RESTART_LIMIT = 5  # restarts within RESTART_WINDOW_S: more is a crash loop
RESTART_WINDOW_S = 60.0
BIND_ATTEMPTS = 20  # starts on the same ports while the dead fleet's workers still hold them (they end within 2 s)
BIND_WAIT_S = 0.5
def crash_looping(restarts: list[float], now: float) -> bool:
    """True when ``restarts`` (monotonic times) hold RESTART_LIMIT within the last RESTART_WINDOW_S: the router's
    rule and the fleet's (recovery.py)."""
    return sum(1 for w in restarts if now - w < RESTART_WINDOW_S) >= RESTART_LIMIT


PACE_WINDOW_S = 1.0  # wall s over which the fleet's pace is measured (the agents' clocks fit their rate over 1 s)


class FlySitl:
    """The fleet fly flies, restarted in place: ``proc``, ``truth()``, ``crashes()`` and ``stop()`` as a
    FleetProcess's, over every fleet of the run (sim time and crash counts continue)."""

    def __init__(self, fleet: FleetProcess, utc_start: float, timeout: float, sitl_log: IO[bytes], log: Path,
                 keep: Callable[[FlySitl], None] = lambda _s: None) -> None:  # fmt: skip
        self.fleet = fleet
        self.cfg: FleetConfig = fleet.config
        self.utc_start = utc_start  # UTC of the run's sim t = 0
        self.timeout = timeout  # s a restarted fleet may take to be ready
        self._sitl_log = sitl_log
        self._log = log
        self.offset = 0.0  # the running fleet's sim t = 0, in the run's sim time
        self.restarts: list[float] = []  # wall (monotonic) time of every restart
        self._last_t = 0.0
        self._last_wall = time.time()  # unix wall time of the last truth sample read
        self._pace: deque[tuple[float, float]] = deque()  # (wall, run sim time) of the last PACE_WINDOW_S of reads
        self._crashes = np.zeros(self.cfg.vehicles, dtype=np.int64)  # crashes of the fleets that died
        keep(self)

    @property
    def proc(self) -> subprocess.Popen[str] | None:
        return self.fleet.proc

    def dead(self) -> bool:
        return self.fleet.proc is not None and self.fleet.proc.poll() is not None

    def truth(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(sim time of the run, (B, 23) state rows, (B, 3) spawn offsets) of the running fleet."""
        t, rows, spawn = self.fleet.truth()
        self._last_t, self._last_wall = self.offset + t, time.time()
        pace = self._pace
        pace.append((self._last_wall, self._last_t))
        while len(pace) > 2 and pace[-1][0] - pace[1][0] >= PACE_WINDOW_S:
            pace.popleft()
        return self._last_t, rows, spawn

    def crashes(self) -> list[int]:
        return [int(c) for c in self._crashes + np.asarray(self.fleet.crashes(), dtype=np.int64)]

    def rate(self) -> float:
        """Sim s per wall s the fleet ran at over the last PACE_WINDOW_S (0: not known), as the agents' clocks measure
        it: a loaded machine runs slower than --speed, and their clocks continue across the outage at this rate."""
        pace = self._pace
        if len(pace) < 2 or pace[-1][0] - pace[0][0] < 0.5 * PACE_WINDOW_S:
            return 0.0
        return max(0.0, (pace[-1][1] - pace[0][1]) / (pace[-1][0] - pace[0][0]))

    def may_restart(self, now: float) -> bool:
        return not crash_looping(self.restarts, now)

    def restart(self) -> float:
        """Start a new fleet of the same configuration on the same ports (again, while the dead one's ports are
        still held); its sim time continues from the last truth sample plus the outage. Returns its sim t = 0 (run
        sim time)."""
        from flycam_sitl.apps.sitl import FleetProcess

        try:
            self._crashes += np.asarray(self.fleet.crashes(), dtype=np.int64)  # the block outlives its writer
        except (RuntimeError, OSError, ValueError):
            pass
        self.fleet.stop()
        self.restarts.append(time.monotonic())
        cfg = dataclasses.replace(self.cfg, utc_start=None, tlog_append=True,
                                  utc_resume=(self.utc_start + self._last_t, self._last_wall, self.rate()))  # fmt: skip
        self._pace.clear()
        for attempt in range(1, BIND_ATTEMPTS + 1):
            self.fleet = FleetProcess(cfg, ready_timeout=self.timeout, stderr=self._sitl_log.fileno())
            try:
                start_fleet(self.fleet, self._log, last=attempt == BIND_ATTEMPTS)
                self.offset = self._clock_start() - self.utc_start
                self._first_state()
                return self.offset
            except PortsTaken:
                self.fleet.stop()
                self._sitl_log.write(b"fly: the dead fleet's ports are still held; starting again\n")
                self._sitl_log.flush()
                time.sleep(BIND_WAIT_S)
        raise AssertionError("unreachable: the last attempt raises")

    def _clock_start(self) -> float:
        """The UTC of the new fleet's sim t = 0, as it prints it when its loop starts."""
        from flycam_sitl.apps.sitl.multi import CLOCK_LINE

        deadline = time.monotonic() + self.timeout
        while True:
            said = [ln for ln in self.fleet.lines if ln.startswith(CLOCK_LINE)]
            if said:
                return float(said[0][len(CLOCK_LINE):])
            if time.monotonic() > deadline or self.dead():
                raise RuntimeError(f"the restarted SITL fleet did not start its clock within {self.timeout:g} s")
            time.sleep(0.01)

    def _first_state(self) -> None:
        """Wait until the new fleet wrote its first state (a new block reads all zeros until then: no vehicle)."""
        deadline = time.monotonic() + self.timeout
        while not np.any(self.fleet.truth()[1]):
            if time.monotonic() > deadline or self.dead():
                raise RuntimeError(f"the restarted SITL fleet wrote no state within {self.timeout:g} s")
            time.sleep(0.01)

    def stop(self) -> int | None:
        return self.fleet.stop()
