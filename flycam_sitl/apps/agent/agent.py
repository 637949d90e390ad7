"""The agent's loop: vehicle discovery, take-off, offboard entry, then the formation law at 1/dk of vehicle time.

Phases (:class:`phases.Phase`, logged as they change and published in the state flags): CONNECT -> TAKEOFF ->
OFFBOARD -> READY (holding, waiting for the target to start) -> FORMATION. Every wait is a state with a deadline
(:class:`phases.Wait`), never a sleep in the tick loop; exit codes are :class:`phases.ExitCode`. Ticks are driven
by the vehicle's own clock (its telemetry time stamps), so a SITL at --speed K gets setpoints at K/dk per wall
second, and a silent or dead vehicle link gets none: the autopilot's offboard-loss failsafe then takes the vehicle
(PX4 without RC: RTL), as on a real drone. State is published on every tick in every phase.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from flycam_sitl.adapters.config.mission import EndAction, RebootAction
from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.flavour import LandedState, ModeKind
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.mavlink.signing import load_key
from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.adapters.zenoh_bus.cells import CellPublisher
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable, TargetWatch
from flycam_sitl.apps import parent_death, stopping
from flycam_sitl.apps.agent import connect as cn
from flycam_sitl.apps.agent import phases as ph
from flycam_sitl.apps.agent.agent_config import AgentConfig
from flycam_sitl.apps.agent.connect import origin_from_home, request_streams, resolve_origin, set_autopilot_params
from flycam_sitl.apps.agent.phases import AIRBORNE_M, ExitCode, Outcome, Phase, TakeoffSignal, TakeoffWatch, TickState
from flycam_sitl.apps.agent.repeater import repeated
from flycam_sitl.apps.agent.riding import BootEvent, BootWatch, link_ok
from flycam_sitl.apps.agent.setpoints import Setpoints
from flycam_sitl.apps.agent.shared_bus import SharedFeeds
from flycam_sitl.apps.agent.ticking import Handback, TickRun, steady

if TYPE_CHECKING:
    from flycam_sitl.apps.agent.host_loop import HostLoop

__all__ = ["Agent", "AgentConfig", "origin_from_home"]

log = logging.getLogger("flycam_sitl.agent")

TICK_TOLERANCE_S = 1e-3  # a stamp this close before a tick counts (stamps are truncated to whole us / ms)
COMMAND_RETRY_S = 1.0  # vehicle s between tries of a refused arm/take-off (PX4 refuses arming for ~5 s after boot)
STATUS_PERIOD_S = 5.0  # wall s between status lines
#: wall s the tick loop waits for telemetry before it checks the link, the stop flag and the heartbeat again (any
#: datagram ends the wait at once: the loop runs at the telemetry's rate, not at this one's)
POLL_S = 0.05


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
        self.rng = np.random.default_rng([m.seed, cfg.agent_id])
        if cfg.takeoff_altitude is not None:
            self.takeoff_alt = cfg.takeoff_altitude
        else:
            self.takeoff_alt = float(self.rng.uniform(m.init.altitude_min_m, m.init.altitude_max_m))
        self.phase = Phase.CONNECT
        self.setpoints = Setpoints(m, cfg.agent_id, self.rng, cfg.setpoint_kind, cfg.accel_lead_s,
                                   cfg.compensate_latency)  # fmt: skip
        self.seq = 0
        self.stop = False
        self.ticks = 0
        self._ticking = False
        self._own_signals = False  # the process's SIGINT/SIGTERM stop this agent: run(handle_signals=True) says so
        self.boot = BootWatch()
        self.grounded = False  # after a reboot with the mission's on_reboot = "hold": stay on the ground
        self._follow: Callable[[Sequence[float]], None] = lambda _x: None  # moves the subscriptions (cells)
        self.loop: HostLoop | None = None  # a multi-agent host's I/O loop (READY/FORMATION ticks; host_loop.py)

    @property
    def origin(self) -> np.ndarray:
        return self.setpoints.origin

    @origin.setter
    def origin(self, value: np.ndarray) -> None:
        self.setpoints.origin = value

    # ------------------------------------------------------------------ helpers
    def _set_phase(self, phase: Phase) -> None:
        if phase is not self.phase:
            log.info("agent %d: %s -> %s", self.cfg.agent_id, self.phase.name, phase.name)
            self.phase = phase

    def _publish(self, pub: object, link: VehicleLink) -> None:
        tm = link.tm
        self.seq += 1
        state = codec.AgentState(agent_id=self.cfg.agent_id, t=tm.t, x=tm.x + self.origin, v=tm.v, q=tm.q,
                                 flags=ph.state_flags(self.phase, tm), seq=self.seq)  # fmt: skip
        try:
            pub.put(codec.encode_agent(state), state.x)  # type: ignore[attr-defined]
        except codec.PayloadError as exc:
            log.warning("agent %d: not publishing a bad own state: %s", self.cfg.agent_id, exc)
            return
        self._follow(state.x)  # move the subscriptions with the vehicle (cells within rho)

    def _start_ticking(self) -> None:
        """From now on a SIGINT/SIGTERM ends the loop (then Hold); before, it raises KeyboardInterrupt (stopping.py)."""
        self._ticking = True
        if self._own_signals:
            stopping.on_stop(lambda _signum: setattr(self, "stop", True))

    # --------------------------------------------------------------------- run
    def run(self, handle_signals: bool = True) -> int:
        """Fly until stopped; ``handle_signals=False`` when hosted (a thread: the host's signals set ``stop``)."""
        cfg = self.cfg
        self._own_signals = handle_signals  # else the host's signals set ``stop``
        key = None if cfg.signing_key is None else load_key(cfg.signing_key)
        with VehicleLink(cfg.mavlink_url, cfg.sysid, key) as link:
            log.info("agent %d: waiting for a vehicle on %s", cfg.agent_id, cfg.mavlink_url)
            deadline = time.monotonic() + cfg.connect_timeout_s
            link.wait_vehicle(cfg.connect_timeout_s, need_position=False)
            # ask before waiting: ArduPilot streams nothing until asked (PX4 streams these anyway)
            request_streams(link, cfg.agent_id, 1.0 / self.law.dk)
            link.wait_vehicle(max(deadline - time.monotonic(), 0.0))
            cn.wait_team_clock(link, cfg.agent_id, link.tm.flavour.home_wait_s)  # before any wait on vehicle time
            set_autopilot_params(link, cfg.mission, cfg.agent_id)
            self.origin = resolve_origin(link, cfg.local_origin, cfg.geo_origin, cfg.agent_id)
            return self._loop(link)

    def _loop(self, link: VehicleLink) -> int:
        cfg = self.cfg
        z = self.bus
        dk = self.law.dk
        pub = CellPublisher(z, cfg.fleet, cfg.agent_id, self.law.rho)  # states and liveliness by spatial cell
        repeating = repeated(link, cfg.setpoint_repeat_s, cfg.agent_id)  # while the law is late (repeater.py)
        try:
            if self.feeds is not None:  # hosted: the host's subscriptions feed our own table
                self._start_ticking()
                self._follow = partial(self.feeds.follow, cfg.agent_id)
                return self._ticks(link, self.feeds.table(cfg.agent_id), self.feeds.watch, pub, dk)
            table = NeighbourTable(own_id=cfg.agent_id)
            watch = TargetWatch()
            with table.attached(z, cfg.fleet, near=link.tm.x + self.origin, rho=self.law.rho), \
                    watch.attached(z, cfg.fleet):  # fmt: skip
                self._start_ticking()
                self._follow = table.follow
                return self._ticks(link, table, watch, pub, dk)
        finally:
            pub.close()
            repeating.close()

    def _ticks(self, link: VehicleLink, table: NeighbourTable, watch: TargetWatch, pub: CellPublisher,
               dk: float) -> int:  # fmt: skip
        run = TickRun(link, table, watch, pub, dk, TickState(next_tick=link.tm.t, lost=ph.lost_wait(),
                                                            ready=ph.ready_wait(),
                                                            clock_moved_s=link.clock.moved_s))  # fmt: skip
        while not self.stop and run.code is None:
            if self.loop is not None and steady(self, run):  # hosted: the host's I/O loop ticks READY/FORMATION
                self.loop.serve(self, run)  # until it hands us back (ticking.Handback)
                if run.handback is Handback.FAILED and run.error is not None:
                    raise run.error
                if run.handback is Handback.REBOOTED:  # the rest of that tick, here, where waiting is fine
                    run.st = self._after_reboot(link, run.st)
                    self._tick_due(run, time.monotonic())
                continue
            link.poll(POLL_S)
            self.tick(run, time.monotonic())
        code = run.code
        if code is ExitCode.LEFT_OFFBOARD:
            return int(code)  # the autopilot (pilot, failsafe) has the vehicle: do not fight it
        # stopped or giving up: hand the vehicle to Hold explicitly (a clean stop: LAND if [mission] on_end says so);
        # not if fly died: no SITL left to answer
        try:
            if not parent_death.orphaned():
                control.hand_over(link, land=code in (None, ExitCode.OK) and self.cfg.mission.on_end is EndAction.LAND)
        except control.CommandFailed as exc:
            log.warning("agent %d: %s", self.cfg.agent_id, exc)
        return int(ExitCode.OK if code is None else code)

    def tick(self, run: TickRun, now_w: float, hosted: bool = False) -> None:
        """What the loop does with fresh telemetry (or none within POLL_S): check the link and the boot, and tick
        if due. ``hosted``: on a host's I/O loop, which never waits: a reboot is handed back (``run.handback``)."""
        link, st = run.link, run.st
        if not link_ok(self.cfg.agent_id, link, st, now_w):
            return
        if link.clock.moved_s != st.clock_moved_s:
            self._clock_moved(link, st)
        boot = self.boot.update(link.tm.t_boot, link.clock.resets)
        if boot is BootEvent.PENDING:
            return
        if boot is BootEvent.REBOOTED:
            if hosted:
                run.handback = Handback.REBOOTED
                return
            run.st = self._after_reboot(link, st)
        self._tick_due(run, now_w)

    def _tick_due(self, run: TickRun, now_w: float) -> None:
        link, st, t = run.link, run.st, run.link.tm.t
        if t < st.next_tick - TICK_TOLERANCE_S:
            return
        st.next_tick = max(st.next_tick + run.dk, t - run.dk)  # keep the 1/dk grid; never burst to catch up
        self.ticks += 1
        run.code = self._step(link, run.table, run.watch, st)
        if run.code is not None:
            return
        self._publish(run.pub, link)
        if now_w - st.last_status > STATUS_PERIOD_S:
            st.last_status = now_w
            sp = self.setpoints
            log.info("agent %d: t=%.2f phase=%s %s neighbours=%s rejected=%d traffic=%s lead=%.0f ms (mean %.0f) %s",
                     self.cfg.agent_id, t, self.phase.name, ph.vehicle_values(link.tm), run.table.present_ids(t),
                     run.table.rejected + run.watch.rejected, [s.agent_id for s in run.table.traffic(t)],
                     1e3 * sp.lead_s, 1e3 * sp.lead_sum_s / max(sp.lead_count, 1), cn.clock_report(link))  # fmt: skip

    def _clock_moved(self, link: VehicleLink, st: TickState) -> None:
        """The vehicle's clock moved onto the team clock under the running loop (its first UTC came late, or a
        reboot's new fit): the loop's vehicle times move with it (no wait expires, no tick bursts, for that)."""
        dt = link.clock.moved_s - st.clock_moved_s
        st.move_times(dt)
        if abs(dt) > 1.0:  # not a reboot's new fit (ms): the UTC came after the agent started on the boot clock
            log.warning("agent %d: the vehicle's UTC came (SYSTEM_TIME) after the start on its boot clock: now on "
                        "the team clock (its clock moved %+.3f s; the waits moved with it)", self.cfg.agent_id,
                        dt)  # fmt: skip

    def _after_reboot(self, link: VehicleLink, st: TickState) -> TickState:
        """The vehicle rebooted (or its SITL restarted): it is on the ground at its spawn point, disarmed, with its
        stream rates (and, a new SITL process, its parameters) forgotten. Ask for them again and start over from
        CONNECT (take-off, OFFBOARD, READY, FORMATION), or stay on the ground (on_reboot = "hold")."""
        cfg, tm = self.cfg, link.tm
        self.grounded = cfg.mission.on_reboot is RebootAction.HOLD
        then = ("staying on the ground (mission on_reboot = hold)" if self.grounded else
                "re-running the start-up (arm, take-off, OFFBOARD) to rejoin the formation")  # fmt: skip
        log.warning("agent %d: vehicle rebooted or its SITL restarted (boot time went back from %.2f s to %.2f s; "
                    "reboot %d): %s; %s", cfg.agent_id, self.boot.before, tm.t_boot, self.boot.reboots,
                    ph.vehicle_values(tm), then)  # fmt: skip
        request_streams(link, cfg.agent_id, 1.0 / self.law.dk)
        set_autopilot_params(link, self.cfg.mission, self.cfg.agent_id)
        self.setpoints.hold_x = None
        self._set_phase(Phase.CONNECT)
        return TickState(next_tick=link.tm.t, lost=ph.lost_wait(), ready=ph.ready_wait(), last_status=st.last_status,
                         clock_moved_s=link.clock.moved_s)  # fmt: skip

    def _step(self, link: VehicleLink, table: NeighbourTable, watch: TargetWatch, st: TickState) -> ExitCode | None:
        if self.grounded:
            return None  # on_reboot = "hold": on the ground, disarmed, no setpoints; state still published
        if self.phase is Phase.CONNECT:
            tm = link.tm
            if tm.armed and -tm.x[2] > AIRBORNE_M:  # already flying (agent restarted): take it back from the failsafe
                log.info("agent %d: re-found its vehicle airborne in %s; taking it back into OFFBOARD: %s",
                         self.cfg.agent_id, tm.mode_name, ph.vehicle_values(tm))  # fmt: skip
                self._enter_offboard(st, link.tm.t, link)
            else:
                self._set_phase(Phase.TAKEOFF)
                st.wait = ph.command_wait(self.cfg.takeoff_timeout_s).start(tm.t)
        if self.phase is Phase.TAKEOFF:
            return self._step_takeoff(link, st)
        if self.phase is Phase.OFFBOARD:
            return self._step_offboard(link, st)
        return self._step_mission(link, table, watch, st)

    def _step_takeoff(self, link: VehicleLink, st: TickState) -> ExitCode | None:
        """Arm and command the take-off (retried every COMMAND_RETRY_S), then wait for its completion."""
        tm, t, cfg = link.tm, link.tm.t, self.cfg
        assert st.wait is not None
        if st.takeoff is None:
            if st.wait.expired(t):
                return self._takeoff_timeout(st, t, link, airborne=False)
            if t < st.retry_at:
                return None
            try:
                if not tm.armed:
                    control.arm_for_takeoff(link)  # ArduCopter: GUIDED first
                control.takeoff(link, self.takeoff_alt)
            except control.CommandFailed as exc:
                log.warning("agent %d: %s; retrying in %g s", cfg.agent_id, exc, COMMAND_RETRY_S)
                st.retry_at = t + COMMAND_RETRY_S
                return None
            st.takeoff = TakeoffWatch(self.takeoff_alt)
            st.wait = ph.climb_wait(self.takeoff_alt, cfg.takeoff_timeout_s).start(t)
            return None
        ph.check_announced(cfg.agent_id, tm, self.takeoff_alt, st.takeoff)
        signal_ = st.takeoff.update(tm.mode, tm.landed_state, -tm.x[2])
        if signal_ is not TakeoffSignal.NONE:
            log.info("agent %d: take-off complete (%s): %s", cfg.agent_id, signal_.value, ph.vehicle_values(link.tm))
            self.setpoints.hold_at_altitude(link, self.takeoff_alt)
            self._enter_offboard(st, t, link)
        elif st.wait.expired(t):
            airborne = -tm.x[2] > AIRBORNE_M or tm.landed_state is LandedState.IN_AIR
            return self._takeoff_timeout(st, t, link, airborne)
        return None

    def _takeoff_timeout(self, st: TickState, t: float, link: VehicleLink, airborne: bool) -> ExitCode | None:
        """A take-off wait expired: go on to OFFBOARD if its outcome allows it and the vehicle is airborne, else give
        up with its exit code."""
        assert st.wait is not None
        wait, last = st.wait, ph.vehicle_values(link.tm)
        if airborne and wait.outcome is Outcome.GO_ON:
            log.warning(wait.message(self.cfg.agent_id, t, last))
            self.setpoints.hold_at_altitude(link, self.takeoff_alt)
            self._enter_offboard(st, t, link)
            return None
        log.error(wait.message(self.cfg.agent_id, t, last, Outcome.GIVE_UP))
        return wait.exit_code

    def _enter_offboard(self, st: TickState, t: float, link: VehicleLink) -> None:
        self._set_phase(Phase.OFFBOARD)
        st.stream_since = t
        st.retry_at = t + link.tm.flavour.offboard_stream_s
        st.wait = ph.offboard_wait(self.cfg.offboard_timeout_s).start(t)

    def _step_offboard(self, link: VehicleLink, st: TickState) -> ExitCode | None:
        """Stream hold setpoints; DO_SET_MODE OFFBOARD (ArduCopter: GUIDED) once they flowed the flavour's
        offboard_stream_s (PX4 1.3 s; again every max(that, COMMAND_RETRY_S) until the heartbeat shows it: PX4
        accepts and then may not switch)."""
        tm, t = link.tm, link.tm.t
        self.setpoints.hold(link)
        # a vehicle already in OFFBOARD (agent restarted, link back) counts once our stream has flowed: until then
        # the autopilot's offboard-loss failsafe may still take it, and the heartbeat we hold may be older than that
        if tm.mode is ModeKind.OFFBOARD and t - st.stream_since >= tm.flavour.offboard_stream_s:
            self._set_phase(Phase.READY)
            st.ready.start(t)
            return None
        assert st.wait is not None
        if st.wait.expired(t):
            log.error(st.wait.message(self.cfg.agent_id, t, ph.vehicle_values(tm)))
            return st.wait.exit_code
        if t >= st.retry_at:
            st.retry_at = t + max(tm.flavour.offboard_stream_s, COMMAND_RETRY_S)
            try:
                control.offboard(link)
            except control.CommandFailed as exc:
                log.warning("agent %d: %s; retrying", self.cfg.agent_id, exc)
        return None

    def _resume_after_link_loss(self, link: VehicleLink, st: TickState) -> bool:
        """After the vehicle link came back: at the first fresh heartbeat, a vehicle out of OFFBOARD was put there
        by the autopilot's offboard-loss failsafe (our setpoints stopped), not by a pilot: take it back into
        OFFBOARD (hold where it is, then the formation again). True if it does."""
        tm = link.tm
        if st.link_back_wall is None or tm.last_heartbeat_wall <= st.link_back_wall:
            return False  # no heartbeat since the link came back: the mode we know is stale
        st.link_back_wall = None
        if tm.mode is ModeKind.OFFBOARD:
            return False
        log.warning("agent %d: vehicle in %s after the link loss (offboard-loss failsafe); taking it back into "
                    "OFFBOARD: %s", self.cfg.agent_id, tm.mode_name, ph.vehicle_values(tm))  # fmt: skip
        self.setpoints.hold_x = None
        self._enter_offboard(st, tm.t, link)
        return True

    def _step_mission(self, link: VehicleLink, table: NeighbourTable, watch: TargetWatch,
                      st: TickState) -> ExitCode | None:  # fmt: skip
        """READY (hold until the target starts; logs every READY_LOG_S, outcome retry) and FORMATION."""
        tm, t, cfg = link.tm, link.tm.t, self.cfg
        target = watch.latest(t if tm.on_team_clock else None)  # staleness on the vehicle's (the target's) clock
        if st.link_back_wall is not None and self._resume_after_link_loss(link, st):
            return None
        # after a link loss the mode is judged on the first heartbeat after it (above), never here: one that came in
        # the same datagrams as the telemetry that ended the loss counts as before it, and its failsafe mode (RTL)
        # must be taken back, not taken for a pilot's
        if st.link_back_wall is None and tm.mode is not ModeKind.OFFBOARD and tm.last_heartbeat_wall > 0:
            log.warning("agent %d: vehicle left OFFBOARD (%s); stopping (exit %s)", cfg.agent_id, tm.mode_name,
                        ExitCode.LEFT_OFFBOARD.name)  # fmt: skip
            return ExitCode.LEFT_OFFBOARD
        if target is None or not target.started:  # hold; a lost target's formation still avoids its neighbours
            self.setpoints.hold(link, table if self.phase is Phase.FORMATION else None)
            last = "no fresh target sample" if target is None else f"target at rest (its t={target.t:.2f} s)"
            if self.phase is Phase.FORMATION and st.target_lost_since is None:  # target died or restarted: hold
                log.warning("agent %d: target lost (%s); holding position until it is back", cfg.agent_id, last)
                st.target_lost_since = t
            elif self.phase is Phase.READY and st.ready.expired(t):
                log.info(st.ready.message(cfg.agent_id, t, last))
                st.ready.start(t)
            return None
        if st.target_lost_since is not None:
            log.info("agent %d: target back after %.1f s (its t0=%.2f s); resuming the formation", cfg.agent_id,
                     t - st.target_lost_since, target.t0)  # fmt: skip
            st.target_lost_since = None
        if self.phase is Phase.READY:
            self._set_phase(Phase.FORMATION)
        self.setpoints.formation(link, table, target)
        if cfg.duration_s is not None and t - target.t0 >= cfg.duration_s:
            log.info("agent %d: mission time %.1f s done", cfg.agent_id, t - target.t0)
            self.stop = True
        return None
