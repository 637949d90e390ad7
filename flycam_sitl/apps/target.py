"""``flycam-sitl target``: publish the mission's target (pose, velocity, acceleration, size) on Zenoh at >= 25 Hz.

Clock: ``--clock wall`` (default) counts wall seconds x ``--speed``; ``--clock utc`` is this host's UTC (a host
whose clock is disciplined by NTP or GPS, like the vehicles' GPS time); ``--clock mavlink:URL`` follows the team
clock through a vehicle's link: the UTC its SYSTEM_TIME reports (the clock every vehicle of the team shares; the
agents stamp on it too), extrapolated between samples with the time stamps of its telemetry (e.g. a SITL's GCS port
``udpin:127.0.0.1:14550``), so a SITL at --speed K and the target agree on time; a vehicle that reports no UTC
leaves the target on that vehicle's boot clock (logged).
The target rests at its start pose until ``--wait-agents`` agents report READY (or
``--start-timeout`` s of that clock passed), then runs its trajectory from t0 = that instant.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.zenoh_bus import codec, keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable
from flycam_sitl.apps import cli_types as ct
from flycam_sitl.apps import stopping
from flycam_sitl.apps.bus_setup import add_security_arguments, configure_logging, load_bus_setup
from flycam_sitl.core.target import TargetTrajectory, target_state

_RATE = ct.number(25.0, 1000.0, unit="Hz")

HELP = "publish the moving target of a mission on Zenoh (pose, velocity, size) at >= 25 Hz"

log = logging.getLogger("flycam_sitl.target")
LOG_PERIOD_S = 5.0  # wall s between progress lines


def _clock(text: str) -> str:
    if text in ("wall", "utc") or (text.startswith("mavlink:") and len(text) > len("mavlink:")):
        return text
    raise argparse.ArgumentTypeError(f"expected 'wall', 'utc' or 'mavlink:URL', got {text!r}")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", required=True, metavar="FILE", help="mission file (mission/*.toml)")
    p.add_argument("--zenoh", metavar="CONFIG", default=None, help="zenoh config file (default: loopback peer)")
    p.add_argument("--fleet", default=None, help="fleet name in the zenoh keys (default: the mission name)")
    p.add_argument("--clock", type=_clock, default="wall",
                   help="'wall', 'utc' (this host's) or 'mavlink:URL' (the team clock: a vehicle's UTC)")
    p.add_argument("--speed", type=ct.number(0.0), default=1.0, help="wall clock speed-up (with --clock wall)")
    p.add_argument("--rate", type=_RATE, default=50.0, help="publication rate in Hz of the clock (25..1000)")
    p.add_argument("--wait-agents", type=int, default=None, metavar="N",
                   help="start moving once N agents are READY (default: the mission's cameras; 0: at once)")
    p.add_argument("--start-timeout", type=ct.number(0.0), default=300.0, metavar="S",
                   help="start anyway after S s of the clock")
    p.add_argument("--duration", type=ct.number(0.0), default=None, metavar="S", help="exit after S s of mission time")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file for the --clock mavlink: link (as the vehicle's --signing-key)")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_security_arguments(p)


class _Clock:
    def __init__(self, spec: str, speed: float, signing_key: bytes | None = None) -> None:
        self.link = None
        self.speed = speed
        self.w0 = time.monotonic()
        self.utc = spec == "utc"
        self._moved0 = 0.0
        if self.utc:
            self.speed = 1.0
        if spec.startswith("mavlink:"):
            from flycam_sitl.adapters.mavlink.client.link import VehicleLink

            self.link = VehicleLink(spec[len("mavlink:"):], signing_key=signing_key)

    def start(self, timeout: float = 60.0) -> None:
        if self.link is not None:
            self.link.wait_vehicle(timeout, need_position=False)
            from flycam_sitl.adapters.mavlink.client import control

            try:
                control.request_clock(self.link)  # ArduPilot: nothing with a time stamp streams until asked
            except control.CommandFailed as exc:
                log.warning("target clock: %s", exc)
            deadline = time.monotonic() + timeout
            while not self.link.clock.valid and time.monotonic() < deadline:
                self.link.poll(0.05)
            if not self.link.clock.valid:
                raise TimeoutError(f"no time stamps from {self.link.url}")
            # SYSTEM_TIME: PX4 streams it at 1 Hz (of the vehicle's time), ArduPilot when asked
            wait_s = min(self.link.tm.flavour.home_wait_s, timeout)
            if self.link.poll_until(lambda: self.link is not None and self.link.clock.team.valid, wait_s):
                log.info("target clock: the team clock (UTC from %s's SYSTEM_TIME)", self.link.url)
            else:
                log.warning("target clock: no SYSTEM_TIME with a UTC from %s within %g s of its time: following that "
                            "vehicle's boot clock (agents on other vehicles' clocks will disagree)", self.link.url,
                            wait_s)  # fmt: skip
            self._moved0 = self.link.clock.moved_s

    @property
    def moved_s(self) -> float:
        """How far the clock moved onto the team clock since it started (client/clock.py ``moved_s``; a vehicle's
        UTC that came late)."""
        return 0.0 if self.link is None else self.link.clock.moved_s - self._moved0

    def now(self) -> float:
        if self.link is None:
            if self.utc:
                return time.time()
            return (time.monotonic() - self.w0) * self.speed
        self.link.poll(0.0)
        return self.link.clock.now(time.monotonic())

    def wait_until(self, t: float, stop: threading.Event | None = None) -> None:
        """Until the clock reads ``t``, or ``stop`` is set (a vehicle clock stands still when its SITL is gone)."""
        while stop is None or not stop.is_set():
            now = self.now()
            if now >= t:
                return
            rate = self.speed if self.link is None else max(self.link.clock.rate, 1e-3)
            dt = min((t - now) / rate, 0.02)
            if self.link is None:
                time.sleep(dt)
            else:
                self.link.poll(dt)

    def close(self) -> None:
        if self.link is not None:
            self.link.close()


def waiting_for(cameras: int, ready_ids: set[int], last: dict[int, codec.AgentState]) -> str:
    """The agents the target still waits for, with their last phase if known: ``0 (TAKEOFF), 2 (not heard)``."""
    parts = []
    for i in range(cameras):
        if i in ready_ids:
            continue
        s = last.get(i)
        if s is None:
            parts.append(f"{i} (not heard)")
        elif s.phase is not codec.AgentPhase.UNKNOWN:
            parts.append(f"{i} ({s.phase.name})")
        else:
            parts.append(f"{i} (flags {s.flags:#x})")
    return ", ".join(parts) if parts else "none"


@dataclass
class StartGate:
    """Holds the target at rest until ``wait_n`` agents are READY or ``start_timeout`` s of the clock passed; logs
    every LOG_PERIOD_S wall s which agents it still waits for."""

    wait_n: int
    cameras: int
    start_timeout: float
    t_first: float
    t0: float | None = None
    last_log: float = 0.0

    def moved(self, dt: float, t_next: float) -> float:
        """The clock moved by ``dt`` (onto the team clock): its times here move with it; the moved ``t_next``."""
        self.t_first += dt
        if self.t0 is not None:
            self.t0 += dt
        log.warning("target clock: the vehicle's UTC came after the start on its boot clock: now on the team clock "
                    "(moved %+.3f s; t0 and the start timeout with it)", dt)  # fmt: skip
        return t_next + dt

    def check(self, t: float, agents: NeighbourTable) -> bool:
        """True on the instant the target starts (then t0 = t)."""
        if self.t0 is not None:
            return False
        ready = {s.agent_id for s in agents.present() if s.flags & codec.FLAG_READY}
        timed_out = t - self.t_first >= self.start_timeout
        if len(ready) >= self.wait_n or timed_out:
            self.t0 = t
            why = f"after the start timeout of {self.start_timeout:g} s" if len(ready) < self.wait_n else "READY"
            log.info("target: started at t=%.3f s (%d agents ready, %s)", t, len(ready), why)
            return True
        if time.monotonic() - self.last_log > LOG_PERIOD_S:
            self.last_log = time.monotonic()
            log.info("target: t=%.2f waiting for %d more READY agent(s) of %d (start timeout in %.0f s); not ready: %s",
                     t, self.wait_n - len(ready), self.wait_n, self.start_timeout - (t - self.t_first),
                     waiting_for(self.cameras, ready, agents.last_states()))  # fmt: skip
        return False


def target_message(traj: TargetTrajectory, size: np.ndarray, t: float, t0: float | None,
                   seq: int) -> codec.TargetState:  # fmt: skip
    """The sample at clock time ``t``: at rest at the start pose before t0, then along the trajectory."""
    moving = t0 is not None
    st = target_state(traj, [t - t0 if t0 is not None else 0.0])
    yaw = float(st.yaw[0])
    zero = np.zeros(3)
    return codec.TargetState(
        t=t,
        x=st.x[0],
        v=st.v[0] if moving else zero,
        a=st.a[0] if moving else zero,
        q=np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]),
        omega=np.array([0.0, 0.0, float(st.yaw_rate[0]) if moving else 0.0]),
        alpha=np.array([0.0, 0.0, float(st.yaw_acc[0]) if moving else 0.0]),
        size=size,
        t0=t0 if t0 is not None else t,
        flags=codec.TARGET_STARTED if moving else 0,
        seq=seq,
    )


def _publish(args: argparse.Namespace, mission: Mission, fleet: str, z: Any, clock: _Clock, wait_n: int,
             stop: threading.Event) -> None:  # fmt: skip
    """Publish at args.rate of the clock until ``stop`` or args.duration of mission time."""
    traj, size = mission.target, np.array(mission.target.size)
    token = z.liveliness().declare_token(keys.target_alive(fleet))
    pub: Any = session.state_publisher(z, keys.target_state(fleet))
    agents = NeighbourTable(own_id=-1, stale_after_s=2.0)
    try:
        with contextlib.ExitStack() as listening:
            listening.enter_context(agents.attached(z, fleet))
            period = 1.0 / args.rate
            t_next = clock.now()
            gate = StartGate(wait_n, mission.formation.cameras, args.start_timeout, t_next)
            log.info("target %s on %s: waiting for %d READY agents", traj.kind, keys.target_state(fleet), wait_n)
            seq, last_log, moved = 0, 0.0, clock.moved_s
            while not stop.is_set():
                clock.wait_until(t_next, stop)
                if clock.moved_s != moved:  # the vehicle's UTC came late: t0, the start timeout move with the clock
                    t_next, moved = gate.moved(clock.moved_s - moved, t_next), clock.moved_s
                t = max(clock.now(), t_next)
                t_next = max(t_next + period, t - period)
                if gate.check(t, agents):
                    listening.close()  # agents' states are not needed any more: save their CPU
                msg = target_message(traj, size, t, gate.t0, seq)
                seq += 1
                pub.put(codec.encode_target(msg))
                if time.monotonic() - last_log > LOG_PERIOD_S:
                    last_log = time.monotonic()
                    log.info("target: t=%.2f mission t=%.2f x=%s", t, t - (gate.t0 or t), np.round(msg.x, 2).tolist())
                if args.duration is not None and gate.t0 is not None and t - gate.t0 >= args.duration:
                    return
    finally:
        pub.undeclare()
        token.undeclare()


def run(args: argparse.Namespace) -> int:
    configure_logging(args.log_level)
    setup = load_bus_setup(args, "target")
    if setup is None:
        return 2
    wait_n = setup.mission.formation.cameras if args.wait_agents is None else args.wait_agents
    if wait_n < 0:
        sys.stderr.write("flycam-sitl target: error: --wait-agents must be >= 0\n")
        return 2
    from flycam_sitl.adapters.mavlink.signing import SigningKeyError, load_key

    try:
        key = None if args.signing_key is None else load_key(args.signing_key)
    except SigningKeyError as exc:
        sys.stderr.write(f"flycam-sitl target: error: {exc}\n")
        return 2
    clock = _Clock(args.clock, args.speed, key)
    try:
        clock.start()  # a SIGINT/SIGTERM until the publishing loop runs raises KeyboardInterrupt (apps/stopping.py)
        with session.open_session(setup.zenoh_config) as z:
            stop = stopping.stop_event()  # from here the first SIGINT/SIGTERM ends the loop
            _publish(args, setup.mission, setup.fleet, z, clock, wait_n, stop)
    except (TimeoutError, ConnectionError) as exc:
        log.error("target: %s", exc)
        return 1
    finally:
        stopping.on_stop(None)
        clock.close()
    return 0
