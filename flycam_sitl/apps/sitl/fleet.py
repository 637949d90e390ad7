"""The batched fleet loop: one core advance call per frame for all vehicles, protocol work only when due.

A frame is ``frame_steps`` physics steps (default 5 x 2 ms = 10 ms of sim time). Per frame:
1. physics: the position-control envelope (apps/sitl/envelope.py) rewrites the rows of the vehicles whose
   autopilot controls position, then ``core.sim.advance_inplace`` once for the whole fleet (once per distinct
   airframe if a vehicle's airframe parameters were changed), setpoints held and propagated by the kernel, the
   world's wind as input (world.py);
2. vectorized bookkeeping: finite guard, finished ramps, yaw-rate integration;
3. vehicle timers (10 Hz, staggered over the fleet);
4. telemetry: the stream table says which (vehicle, link, message) are due; only those are encoded;
5. I/O until the frame's wall-clock deadline (sim time / speed): one selector over every socket, datagrams decoded
   and handled as they arrive, answers flushed per socket.
"""

from __future__ import annotations

import contextlib
import logging
import math
import selectors
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.world import FailsafeClock
from flycam_sitl.adapters.mavlink import addressing
from flycam_sitl.adapters.mavlink.addressing import VehicleAddress
from flycam_sitl.adapters.mavlink.geo import LocalFrame
from flycam_sitl.adapters.mavlink.link import Link
from flycam_sitl.adapters.mavlink.params import ParamTable
from flycam_sitl.adapters.mavlink.signing import SigningConfig
from flycam_sitl.adapters.mavlink.telemetry import LINK_GCS, Snapshot, StreamTable, make_snapshot
from flycam_sitl.adapters.mavlink.tlog import TlogWriter
from flycam_sitl.apps.sitl.arrays import FleetArrays
from flycam_sitl.apps.sitl.batch_streams import StreamQueue
from flycam_sitl.apps.sitl.battery import FleetBattery, sim_battery_params
from flycam_sitl.apps.sitl.config import FleetConfig
from flycam_sitl.apps.sitl.crash import CrashDetector
from flycam_sitl.apps.sitl.failures import failed_estimate
from flycam_sitl.apps.sitl.flight_log import FleetFlightLog, rows_for
from flycam_sitl.apps.sitl.flush import FlushPlan
from flycam_sitl.apps.sitl.inbound import Inbound
from flycam_sitl.apps.sitl.isolation import Isolation
from flycam_sitl.apps.sitl.personality import PERSONALITIES, Personality
from flycam_sitl.apps.sitl.poll import Poller
from flycam_sitl.apps.sitl.truth import TruthWriter
from flycam_sitl.apps.sitl.vehicle import Vehicle
from flycam_sitl.apps.sitl.world import World, world_params
from flycam_sitl.core.airframe import P_DRAG, P_GRAVITY, Airframe
from flycam_sitl.core.sim import PARALLEL_THRESHOLD, advance_inplace
from flycam_sitl.core.state import SL_X, VehicleState

log = logging.getLogger("flycam_sitl.sitl")

MAX_LAG = 1.0  # s of wall time the loop may fall behind (a stall on a busy machine) before it stops catching up
TICK_PERIOD = 0.1  # s, vehicle timers
Observer = Callable[[float, "Fleet"], None]


class Fleet:
    """N simulated vehicles (PX4, ArduCopter) in one loop. ``run()`` blocks; ``start()``/``stop()`` run it in a
    thread."""

    def __init__(self, config: FleetConfig, airframe: Airframe | None = None) -> None:
        problems = config.validate()
        if problems:
            raise ValueError("; ".join(problems))
        self.config = config
        self.airframe = airframe if airframe is not None else load_airframe(config.airframe_path())
        n = config.vehicles
        self.n = n
        self.dt = config.dt
        self.frame_dt = config.frame_dt
        self.speed = config.speed
        self.spawn = spawn = config.spawn_points()
        self.arrays = FleetArrays(VehicleState.on_ground(np.zeros((n, 3))), self.airframe)
        # the autopilot each vehicle simulates (apps/sitl/personality; config.autopilot cycles over the fleet)
        self.personalities: list[type[Personality]] = [PERSONALITIES[config.autopilot_of(i)] for i in range(n)]
        self.personality = self.personalities[0]
        self.crashes = CrashDetector(n)
        self.rebooting: set[int] = set()  # vehicles silent while they reboot (Vehicle.reboot)
        self.world = World(config.world, n, config.seed, config.first_vehicle, config.total)  # docs/world.md
        self._drag = config.world.drag_for(self.airframe.linear_drag)
        self.arrays.params[:, P_DRAG] = self._drag
        self._handlers: list[tuple[Link, Callable[..., None]]] = []
        self._pumps: list[tuple[Link, Callable[..., None]]] = []  # the links with a fault model (held datagrams)
        rates = self.personality.default_rates
        self.streams = StreamTable(n, self.frame_dt, heartbeat_period=min(1.0, self.speed), default_rates=rates)
        for i, kind in enumerate(self.personalities):
            if kind.default_rates is not rates:
                self.streams.set_defaults(i, kind.default_rates)
        self.t = 0.0
        self.frame = 0
        self.wall_start = 0.0
        self.unix_start = time.time() if config.utc_start is None else config.utc_start
        self.overruns = 0
        self.load = 0.0
        self._snap: Snapshot | None = None
        self._snap_frame = -1
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._observers: list[tuple[Observer, int]] = []
        self._airframe_groups: list[np.ndarray] | None = None
        self._params_version = 0
        self.links: list[list[Link]] = []
        self.tlogs: list[TlogWriter] = []
        # the in-memory flight log (flight_log.py); with --tlog the tlog files are the logs
        rows = rows_for(config.flight_log_min, n) if config.tlog_dir is None else 0
        sysids = [config.address(i).sysid for i in range(n)]
        self.flight_log = FleetFlightLog(n, rows, self.unix_start, sysids) if rows else None
        self.selector = selectors.DefaultSelector()
        self._poller = Poller(self.selector)
        self.truth: TruthWriter | None = None
        signing = SigningConfig(config.signing_key) if config.signing_key else None
        world = world_params(config.world) + sim_battery_params(config)
        self._specs = {kind: kind.param_specs(self.airframe) + world for kind in set(self.personalities)}
        self.vehicles: list[Vehicle] = []
        try:
            for i in range(n):
                self._add_vehicle(i, signing)
            self.isolation = Isolation(self.arrays, self.vehicles)  # a bad vehicle is frozen, the others fly on
            self.inbound = Inbound(self)  # hot messages of a frame decoded and applied at once (inbound.py)
            if config.truth_shm:
                self.truth = TruthWriter(config.truth_shm, n, spawn, config.sysid_base)
            self.battery = FleetBattery(self)  # the packs (apps/sitl/battery.py), stepped once per frame
        except BaseException:
            self.close()
            raise
        if not config.gcs_port:
            self.streams.interval[:, LINK_GCS, :] = math.inf
            self.streams.next_due[:, LINK_GCS, :] = math.inf
        # load the compiled kernel now (numba cache), not in the first frame of the real-time loop
        warm = FleetArrays(VehicleState.on_ground(np.zeros((1, 3))), self.airframe)
        advance_inplace(warm.state, warm.setpoint, warm.params[0], self.dt, 1, True, parallel=n >= PARALLEL_THRESHOLD)
        warm.hold(0)
        warm.envelope_frame(self.frame_dt)
        every = max(1, round(TICK_PERIOD / self.frame_dt))
        self._tick_every = every
        self._tick_groups = [list(range(k, n, every)) for k in range(every)]
        self._flush = FlushPlan(self.links, staged=True)  # when each link's telemetry goes out (flush.py)
        self.stream_queue = StreamQueue(self, config.telemetry_encoder)

    # ------------------------------------------------------------------ setup
    def _add_vehicle(self, i: int, signing: SigningConfig | None) -> None:
        """Vehicle i: its links (and tlog), parameter table, personality, geographic frame; its sockets polled."""
        config = self.config
        addr = config.address(i)
        sysid, tlog, k = addr.sysid, None, config.first_vehicle + i + 1
        if config.tlog_dir is not None:  # named by index: sysids repeat from block to block
            tlog = TlogWriter(Path(config.tlog_dir) / f"vehicle_{k:03d}.tlog", append=config.tlog_append)
            self.tlogs.append(tlog)
        links = [self._open(i, f"api{i}", sysid, addr.api_local, addr.api_port, signing, tlog)]
        if addr.gcs_port:
            links.append(self._open(i, f"gcs{i}", sysid, addr.gcs_local, addr.gcs_port, signing, tlog))
        self.links.append(links)
        kind = self.personalities[i]
        for link in links:
            link.fixed_peer = kind.link_fixed_peer
        params = ParamTable(self._specs[kind], {kind.sysid_param: sysid, "FC_DRAG": self._drag},
                            bytewise=kind.bytewise_params)
        lat0, lon0, alt0 = config.home
        home_alt = alt0 + float(self.world.home_alt_bias[i])  # the vehicle's own idea of its origin's altitude
        v = Vehicle(i, sysid, self.arrays, self.streams, params, links, self._clock, home_alt, kind)
        v.boot_time = -float(self.world.clock_offset[i])  # its boot clock started this long before sim t = 0
        v.clock_rate = float(self.world.clock_rate[i])
        if config.world.failsafe_clock is FailsafeClock.WALL and math.isfinite(config.speed):
            v.failsafe_wall_rate = config.speed
        v.personality.configure(config.world)
        v.snapshot_fn = self.telemetry_snapshot
        v.flight_log = self.flight_log
        if not kind.envelope_at_start:
            self.arrays.set_envelope(i, False)
        v.on_reboot.append(self.crashes.reset)
        v.rebooting = self.rebooting
        v.local_frame = LocalFrame(lat0, lon0, home_alt, float(self.spawn[i, 0]), float(self.spawn[i, 1]))
        params.on_change.append(self._param_changed)
        params.on_change.append(lambda name, value: self._world_param(i, name, value))
        self.vehicles.append(v)
        for li, link in enumerate(links):
            handler = self._handler(v, li)
            self.selector.register(link.sock, selectors.EVENT_READ, (link, handler))
            link.faults = self.world.link_faults(i, li)
            self._handlers.append((link, handler))
        self._pumps = [(link, h) for link, h in self._handlers if link.faults is not None]

    def _world_param(self, i: int, name: str, value: float) -> None:
        self.world.set_param(i, name, value, self.links[i])  # a SIM_* parameter of vehicle i (world.py)
        self._pumps = [(link, h) for link, h in self._handlers if link.faults is not None]

    def _open(self, i: int, name: str, sysid: int, local: int, remote: int, signing: SigningConfig | None,
              tlog: TlogWriter | None) -> Link:  # fmt: skip
        cfg = self.config
        try:
            return Link(name, sysid, cfg.bind, local, (cfg.remote_host, remote), signing, tlog, clock=self._clock)
        except OSError as exc:
            raise OSError(exc.errno, f"vehicle {i} (sysid {sysid}): cannot bind {cfg.bind}:{local}: "
                                     f"{exc.strerror}") from None  # fmt: skip

    def _handler(self, v: Vehicle, li: int) -> Callable[..., None]:
        return lambda msg: self.isolation.handle(v, msg, li)

    def _clock(self) -> float:  # the links' time stamps (tlog): sim time
        return self.t

    def _param_changed(self, name: str, value: float) -> None:
        if name.startswith("FC_") and name not in ("FC_SP_PROPAGATE", "FC_ENVELOPE"):
            self._airframe_groups = None

    def describe(self) -> list[str]:
        """The address rule, then one line per vehicle (sysid and ports) or, for big fleets, per block."""
        cfg = self.config
        return addressing.describe(len(self.vehicles), cfg, cfg.bind, cfg.remote_host, first=cfg.first_vehicle)

    def address(self, i: int) -> VehicleAddress:
        """Block, sysid and ports of vehicle i."""
        return self.config.address(i)

    def add_observer(self, fn: Observer, every_frames: int = 1) -> None:
        """Call ``fn(t_sim, fleet)`` from the loop every ``every_frames`` frames (keep it short)."""
        self._observers.append((fn, max(1, int(every_frames))))

    # ------------------------------------------------------------- truth
    def snapshot(self) -> tuple[float, VehicleState]:
        """Ground truth (thread-safe): sim time and a state copy with positions in the fleet frame."""
        with self._lock:
            data = self.arrays.state.data.copy()
            t = self.t
        data[:, SL_X] += self.spawn
        return t, VehicleState(data)

    def telemetry_snapshot(self) -> Snapshot:
        if self._snap is None or self._snap_frame != self.frame:
            a = self.arrays
            st = a.state
            accel = (st.v - a.prev_v) / self.frame_dt
            noise = self.world.noise  # the reported estimate: the truth plus its errors (estimate.py)
            x, v, R = noise.apply(st.x, st.v, st.R)  # noqa: N806
            x, gps = failed_estimate(a.gps_faults, x, noise.gps(), self.t)  # injected GPS failures (failures.py)
            self._snap = make_snapshot(self.t, self.unix_start, self.config.home, x, v, R, st.omega, accel, self.spawn,
                                       self.load, gravity=a.params[:, P_GRAVITY], gps=gps,
                                       alt_bias=self.world.home_alt_bias)  # fmt: skip
            self._snap_frame = self.frame
        return self._snap

    # -------------------------------------------------------------- physics
    def _physics(self) -> None:
        a = self.arrays
        st, sp = a.state, a.setpoint
        np.copyto(a.prev_v, st.v)
        self.crashes.before(st.data)
        if self._airframe_groups is None:
            _, inverse = np.unique(a.params, axis=0, return_inverse=True)
            inverse = inverse.reshape(-1)
            self._airframe_groups = [np.flatnonzero(inverse == g) for g in range(int(inverse.max()) + 1)]
        groups = self._airframe_groups
        wind = self.world.step(self.frame_dt)  # None: still air
        with self._lock:
            a.envelope_frame(self.frame_dt)
            if len(groups) == 1:
                advance_inplace(st, sp, a.params[0], self.dt, self.config.frame_steps, True, wind=wind,
                                motor_health=a.motor_health)
            else:  # vehicles whose airframe parameters were changed run in their own batch
                for idx in groups:
                    sub_st = VehicleState(st.data[idx])
                    sub_sp = type(sp)(sp.data[idx])
                    advance_inplace(sub_st, sub_sp, a.params[idx[0]], self.dt, self.config.frame_steps, True,
                                    wind=None if wind is None else wind[idx], motor_health=a.motor_health[idx])
                    st.data[idx] = sub_st.data
                    sp.data[idx] = sub_sp.data
            self.frame += 1
            self.t = self.frame * self.frame_dt
            self.isolation.after()  # a non-finite or exploded vehicle is frozen and disarmed (isolation.py)

    # ------------------------------------------------------------------ loop
    def step_frame(self) -> None:
        """Advance one frame (physics, bookkeeping, telemetry); no I/O wait."""
        self.inbound.flush()  # the hot messages read since the last frame, applied at once (inbound.py)
        self._physics()
        self.battery.step(self.frame_dt)
        a = self.arrays
        for b, descent, tilt in self.crashes.after(a.state.data):
            self.vehicles[b].crash(descent, tilt)
        for b in a.finish_ramps():
            self.vehicles[b].on_ramp_done()
        a.integrate_yaw(self.frame_dt)
        for b in self._tick_groups[self.frame % self._tick_every]:
            self.isolation.tick(self.vehicles[b])
        bs, ls, ss = self.streams.due_rows(self.t)
        if len(bs):  # batch-encoded or pymavlink (batch_streams.py); vehicles in self.rebooting stay silent
            self.stream_queue.queue(self.telemetry_snapshot(), bs, ls, ss)
        for link, handler in self._pumps:  # datagrams the link fault models held back, now due
            link.pump(handler)
        self._flush.flush(self.frame)  # telemetry every 2 (API) / 5 (GCS) frames, staggered (flush.py)
        if self.flight_log is not None and self.flight_log.due(self.t):
            self.flight_log.record(self.t, self.telemetry_snapshot())
        if self.truth is not None:
            self.truth.write(self.t, a.state.data, self.crashes.count)
        for fn, every in self._observers:
            if self.frame % every == 0:
                fn(self.t, self)

    def _poll(self, timeout: float) -> None:  # ready sockets: one compiled read, then per link (poll.py)
        self._poller.poll(timeout)

    def run(self) -> None:
        """Run until :meth:`stop` (or SIGINT/SIGTERM in the CLI)."""
        speed = self.speed
        self.wall_start = wall0 = time.monotonic()
        t_frame0 = self.t
        busy = 0.0
        next_housekeeping = wall0 + 1.0
        last_sig = [0] * self.n
        try:
            while not self._stop.is_set():
                w0 = time.monotonic()
                self.step_frame()
                target = wall0 + (self.t - t_frame0) / speed if math.isfinite(speed) else w0
                now = time.monotonic()
                busy += now - w0
                if now - target > MAX_LAG:
                    self.overruns += 1
                    log.warning("fleet loop %.2f s behind at sim t=%.2f s: not catching up (overrun %d)",
                                now - target, self.t, self.overruns)  # fmt: skip
                    wall0 += now - target  # give up catching up: real-time factor drops below 1
                    target = now
                while True:
                    remaining = target - now
                    if remaining <= 0:
                        w1 = time.monotonic()
                        self._poll(0)
                        busy += time.monotonic() - w1
                        break
                    self._poll(remaining)
                    now = time.monotonic()
                if now >= next_housekeeping:
                    elapsed = now - next_housekeeping + 1.0
                    self.load = min(1.0, busy / max(elapsed, 1e-6))
                    busy = 0.0
                    next_housekeeping = now + 1.0
                    self._housekeeping(now, last_sig)
        finally:
            for link in (link for links in self.links for link in links):
                link.flush()

    def _housekeeping(self, now: float, last_sig: list[int]) -> None:
        for i, links in enumerate(self.links):
            rejected = 0
            for link in links:
                link.expire_remotes(now)
                rejected += link.stats.bad_signature
            if rejected != last_sig[i]:
                log.warning("vehicle %d: rejected %d frames with a missing or wrong signature (total %d)",
                            self.config.first_vehicle + i + 1, rejected - last_sig[i], rejected)  # fmt: skip
                last_sig[i] = rejected
        for t in self.tlogs:
            t.flush()

    def start(self) -> Fleet:  # the loop in a background thread
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self.run, name="flycam-sitl-fleet", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10)
            self._thread = None

    def close(self) -> None:
        self.stop()
        for links in self.links:
            for link in links:
                with contextlib.suppress(KeyError, ValueError):
                    self.selector.unregister(link.sock)
                link.close()
        self.links = []
        self.selector.close()
        for t in self.tlogs:
            t.close()
        if self.truth is not None:
            self.truth.close()
            self.truth = None

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def real_time_factor(self) -> float:
        return self.t / (time.monotonic() - self.wall_start or math.inf)
