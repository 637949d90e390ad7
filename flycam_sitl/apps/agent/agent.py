"""The agent's loop: vehicle discovery, take-off, offboard entry, then the formation law at 1/dk of vehicle time.

Phases (logged as they change): CONNECT -> TAKEOFF -> OFFBOARD -> READY (holding, waiting for the target to start)
-> FORMATION. Ticks are driven by the vehicle's own clock (its telemetry time stamps), so a SITL at --speed K gets
setpoints at K/dk per wall second, and a silent or dead vehicle link gets none: the autopilot's offboard-loss
failsafe then takes the vehicle (PX4 without RC: RTL), as on a real drone. State is published on every tick in
every phase.
"""

from __future__ import annotations

import logging
import math
import signal
import time
from dataclasses import dataclass

import numpy as np

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME, latlon_to_offset
from flycam_sitl.adapters.zenoh_bus import codec, keys, session
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.apps.agent.sensing import relative_neighbours, target_at
from flycam_sitl.apps.agent.shared_bus import SharedFeeds
from flycam_sitl.core.formation import formation_command, goal_kinematics

log = logging.getLogger("flycam_sitl.agent")

STREAM_BEFORE_OFFBOARD_S = 1.3  # PX4 wants the setpoint stream present > 1 s before OFFBOARD
TICK_TOLERANCE_S = 1e-3  # a stamp this close before a tick counts (stamps are truncated to whole us / ms)
LINK_LOST_S = 1.0  # wall seconds without telemetry -> "vehicle link lost" (setpoints have stopped already)
MAX_LEAD_JERK = 50.0  # m/s^3, cap of the finite-difference jerk used by accel_lead_s


@dataclass(frozen=True)
class AgentConfig:
    agent_id: int
    mavlink_url: str
    mission: Mission
    fleet: str
    sysid: int | None = None
    local_origin: tuple[float, float, float] | None = None  # position of the vehicle's LOCAL_NED origin (m)
    geo_origin: tuple[float, float, float] = DEFAULT_HOME  # origin of the mission frame
    takeoff_altitude: float | None = None  # m; default: seeded draw in the mission's [init] altitude range
    duration_s: float | None = None  # stop after this much mission time (None: run until signalled)
    connect_timeout_s: float = 60.0
    setpoint_kind: str = "va"  # "va": velocity + acceleration + yaw; "pva": plus position
    accel_lead_s: float = 0.0  # s: send a_d + lead * (da_d/dt), a stand-in for the jerk feed-forward MAVLink lacks


def origin_from_home(home: tuple[float, float, float], geo_origin: tuple[float, float, float],
                     home_local: np.ndarray | None) -> np.ndarray:  # fmt: skip
    """Mission-frame position of the autopilot's LOCAL_NED origin from HOME_POSITION (flat earth; the integer
    degE7 latitude/longitude quantise it to about 1 cm)."""
    lat0, lon0, alt0 = geo_origin
    lat, lon, alt = home
    north, east = latlon_to_offset(lat0, lon0, lat, lon)
    down = -(alt - alt0)
    home_ned = np.array([north, east, down])
    return home_ned - (home_local if home_local is not None else np.zeros(3))


class Agent:
    def __init__(self, cfg: AgentConfig, bus: object, feeds: SharedFeeds | None = None) -> None:
        """``bus``: the zenoh session; ``feeds``: the neighbour table and target watch of a multi-agent host
        (:mod:`host`), which subscribes once for all its agents; None: this agent subscribes itself."""
        self.cfg = cfg
        self.feeds = feeds
        m = cfg.mission
        if not 0 <= cfg.agent_id < m.formation.cameras:
            raise ValueError(f"--id {cfg.agent_id}: mission {m.name} has cameras 0..{m.formation.cameras - 1}")
        self.bus = bus
        self.law = m.law
        self.offset = m.formation.offsets()[cfg.agent_id : cfg.agent_id + 1]  # (1, 3)
        self.rng = np.random.default_rng([m.seed, cfg.agent_id])
        if cfg.takeoff_altitude is not None:
            self.takeoff_alt = cfg.takeoff_altitude
        else:
            self.takeoff_alt = float(self.rng.uniform(m.init.altitude_min_m, m.init.altitude_max_m))
        self.phase = "CONNECT"
        self.origin = np.zeros(3)
        self.seq = 0
        self.stop = False
        self.ticks = 0
        self.hold_x: np.ndarray | None = None
        self.hold_yaw = 0.0
        self._a_prev: tuple[float, np.ndarray] | None = None
        self._ticking = False

    # ------------------------------------------------------------------ helpers
    def _set_phase(self, phase: str) -> None:
        if phase != self.phase:
            log.info("agent %d: %s -> %s", self.cfg.agent_id, self.phase, phase)
            self.phase = phase

    def _flags(self, link: VehicleLink) -> int:
        f = 0
        if link.tm.landed_state == 2 or link.tm.x[2] < -0.5:
            f |= codec.FLAG_AIRBORNE
        if link.tm.mode == "OFFBOARD":
            f |= codec.FLAG_OFFBOARD
        if self.phase in ("READY", "FORMATION"):
            f |= codec.FLAG_READY
        return f

    def _publish(self, pub: object, link: VehicleLink) -> None:
        tm = link.tm
        self.seq += 1
        state = codec.AgentState(
            agent_id=self.cfg.agent_id, t=tm.t, x=tm.x + self.origin, v=tm.v, q=tm.q, flags=self._flags(link),
            seq=self.seq,
        )
        try:
            pub.put(codec.encode_agent(state))  # type: ignore[attr-defined]
        except codec.PayloadError as exc:
            log.warning("agent %d: not publishing a bad own state: %s", self.cfg.agent_id, exc)

    def _hold_setpoint(self, link: VehicleLink) -> None:
        if self.hold_x is None:
            self.hold_x = link.tm.x.copy()
            self.hold_yaw = link.tm.yaw
        control.send_setpoint(link, link.tm.t, self.hold_x, np.zeros(3), np.zeros(3), self.hold_yaw)

    def _formation_setpoint(self, link: VehicleLink, table: NeighbourTable, target: codec.TargetState) -> None:
        tm = link.tm
        t = tm.t
        x = tm.x + self.origin
        others = table.present(now_sim=t)
        nb = relative_neighbours(t, x, tm.v, others, self.law.rho, self.cfg.mission.sensing.range_noise_m, self.rng)
        ts = target_at(target, t)
        goals = goal_kinematics(ts, self.offset)
        cmd = formation_command(
            t, x[None, None], tm.v[None, None], tm.R[None, None], goals, nb, ts.heading, self.law, t0=target.t0
        )
        # "va" (default): velocity + acceleration only; the autopilot anchors the reference at its own position when
        # the setpoint arrives (x_d = x_i of eq. 9 at the freshest instant), so link latency cannot bias the position.
        # "pva": also the position x_d = x_i measured at the telemetry time stamp.
        x_d = cmd.x_d[0, 0] - self.origin if self.cfg.setpoint_kind == "pva" else None
        b1, b1_dot = cmd.b1_d[0, 0], cmd.b1_d_dot[0, 0]
        yaw = math.atan2(b1[1], b1[0])
        yaw_rate = float(b1[0] * b1_dot[1] - b1[1] * b1_dot[0])
        a_d = cmd.a_d[0, 0]
        a_sent = a_d
        lead = self.cfg.accel_lead_s
        if lead > 0.0 and self._a_prev is not None and t - self._a_prev[0] > 1e-6:
            # MAVLink carries no jerk: lead the acceleration by the attitude loop's lag instead (docs/agent.md)
            jerk = (a_d - self._a_prev[1]) / (t - self._a_prev[0])
            n = float(np.linalg.norm(jerk))
            if n > MAX_LEAD_JERK:
                jerk *= MAX_LEAD_JERK / n
            a_sent = a_d + lead * jerk
        self._a_prev = (t, a_d.copy())
        control.send_setpoint(link, t, x_d, cmd.v_d[0, 0], a_sent, yaw, yaw_rate)
        self.hold_x = None

    def _on_sigterm(self, *_: object) -> None:
        self.stop = True
        if not self._ticking:  # still discovering the vehicle: nothing to hand over, leave at once
            raise KeyboardInterrupt("SIGTERM")

    # --------------------------------------------------------------------- run
    def run(self, handle_signals: bool = True) -> int:
        """Fly until stopped; ``handle_signals=False`` when hosted (a thread: the host handles SIGTERM and sets
        ``stop``)."""
        cfg = self.cfg
        if handle_signals:
            signal.signal(signal.SIGTERM, self._on_sigterm)
        with VehicleLink(cfg.mavlink_url, cfg.sysid) as link:
            log.info("agent %d: waiting for a vehicle on %s", cfg.agent_id, cfg.mavlink_url)
            link.wait_vehicle(cfg.connect_timeout_s)
            from pymavlink.dialects.v20 import common as mavlink

            # 50 Hz position/attitude; HIGHRES_IMU (microsecond stamps) at 100 Hz so that every position, stamped in
            # whole milliseconds, has a same-instant microsecond stamp (0.5 ms of error is 1 mm at 2 m/s)
            # streams the agent does not read are switched off on this (its own) link: less parsing per tick
            for mid, hz in ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
                            (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0),
                            (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 100.0),
                            (mavlink.MAVLINK_MSG_ID_ATTITUDE, 0.0),
                            (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0.0)):  # fmt: skip
                try:
                    control.set_message_rate(link, mid, hz)
                except control.CommandFailed as exc:
                    log.warning("agent %d: %s (keeping the default rate)", cfg.agent_id, exc)
            self._resolve_origin(link)
            return self._loop(link)

    def _resolve_origin(self, link: VehicleLink) -> None:
        cfg = self.cfg
        if cfg.local_origin is not None:
            self.origin = np.array(cfg.local_origin, dtype=np.float64)
            return
        deadline = time.monotonic() + 10.0
        while link.tm.home_lat_lon_alt is None and time.monotonic() < deadline:
            link.poll(0.05)
        if link.tm.home_lat_lon_alt is None:
            raise TimeoutError("no HOME_POSITION from the vehicle: give --local-origin N,E,D")
        self.origin = origin_from_home(link.tm.home_lat_lon_alt, cfg.geo_origin, link.tm.home_local)
        log.info("agent %d: local origin at %s m in the mission frame (from HOME_POSITION)", cfg.agent_id,
                 np.round(self.origin, 3).tolist())  # fmt: skip

    def _loop(self, link: VehicleLink) -> int:
        cfg = self.cfg
        z = self.bus
        dk = self.law.dk
        token = z.liveliness().declare_token(keys.agent_alive(cfg.fleet, cfg.agent_id))  # type: ignore[attr-defined]
        pub = session.state_publisher(z, keys.agent_state(cfg.fleet, cfg.agent_id))  # type: ignore[arg-type]
        try:
            if self.feeds is not None:  # hosted: the host's one subscription feeds our own table
                self._ticking = True
                return self._ticks(link, self.feeds.table(cfg.agent_id), self.feeds.watch, pub, dk)
            table = NeighbourTable(own_id=cfg.agent_id)
            watch = TargetWatch()
            with table.attached(z, cfg.fleet), watch.attached(z, cfg.fleet):
                self._ticking = True
                return self._ticks(link, table, watch, pub, dk)
        finally:
            pub.undeclare()
            token.undeclare()

    def _ticks(self, link: VehicleLink, table: NeighbourTable, watch: TargetWatch, pub: object, dk: float) -> int:
        cfg = self.cfg
        next_tick = link.tm.t
        stream_since: float | None = None
        lost_logged = False
        takeoff_sent = False
        last_status = 0.0
        while not self.stop:
            link.poll(0.005)
            now_w = time.monotonic()
            if link.link_age(now_w) > LINK_LOST_S:
                if not lost_logged:
                    log.warning("agent %d: vehicle link lost; setpoints stopped (the autopilot's failsafe takes over)",
                                cfg.agent_id)  # fmt: skip
                    lost_logged = True
                continue
            if lost_logged:
                log.info("agent %d: vehicle link back", cfg.agent_id)
                lost_logged = False
            t = link.tm.t
            if t < next_tick - TICK_TOLERANCE_S:
                continue
            next_tick = max(next_tick + dk, t - dk)  # keep the 1/dk grid; never burst to catch up
            self.ticks += 1
            tm = link.tm
            # ---------------------------------------------------------------- phases
            if self.phase == "CONNECT":
                if tm.armed and tm.x[2] < -0.5:  # already flying (agent restarted)
                    self._set_phase("OFFBOARD")
                else:
                    self._set_phase("TAKEOFF")
            if self.phase == "TAKEOFF":
                if not takeoff_sent:
                    try:
                        if not tm.armed:
                            control.arm(link)
                        control.takeoff(link, self.takeoff_alt)
                        takeoff_sent = True
                    except control.CommandFailed as exc:
                        log.warning("agent %d: %s; retrying", cfg.agent_id, exc)
                        time.sleep(0.5)
                        continue
                elif tm.x[2] < -(self.takeoff_alt - 0.3) and abs(tm.v[2]) < 0.3:
                    self._set_phase("OFFBOARD")
                    stream_since = None
            if self.phase == "OFFBOARD":
                self._hold_setpoint(link)
                if stream_since is None:
                    stream_since = t
                if tm.mode == "OFFBOARD":
                    self._set_phase("READY")
                elif t - stream_since >= STREAM_BEFORE_OFFBOARD_S:
                    try:
                        control.offboard(link)
                    except control.CommandFailed as exc:
                        log.warning("agent %d: %s; retrying", cfg.agent_id, exc)
                        stream_since = t
            elif self.phase in ("READY", "FORMATION"):
                target = watch.latest()
                if tm.mode != "OFFBOARD" and tm.last_heartbeat_wall > 0:
                    log.warning("agent %d: vehicle left OFFBOARD (%s); stopping", cfg.agent_id, tm.mode)
                    return 3
                if target is None or not target.started:
                    self._hold_setpoint(link)
                else:
                    if self.phase == "READY":
                        self._set_phase("FORMATION")
                    self._formation_setpoint(link, table, target)
                    if cfg.duration_s is not None and t - target.t0 >= cfg.duration_s:
                        log.info("agent %d: mission time %.1f s done", cfg.agent_id, t - target.t0)
                        self.stop = True
            self._publish(pub, link)
            if now_w - last_status > 5.0:
                last_status = now_w
                log.info("agent %d: t=%.2f phase=%s mode=%s neighbours=%s rejected=%d", cfg.agent_id, t, self.phase,
                         tm.mode, table.present_ids(t), table.rejected + watch.rejected)  # fmt: skip
        # asked to stop: hand the vehicle to the autopilot's Hold explicitly rather than waiting for the failsafe
        try:
            control.hold(link)
        except control.CommandFailed as exc:
            log.warning("agent %d: %s", cfg.agent_id, exc)
        return 0
