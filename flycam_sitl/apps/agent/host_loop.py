"""A multi-agent host's ONE I/O loop: one thread, one selector over the MAVLink sockets of its flying agents.

Each hosted agent starts on its own thread (CONNECT, TAKEOFF, OFFBOARD: commands that wait for acknowledgements) and,
once in READY or FORMATION, hands its tick loop (:class:`ticking.TickRun`) to this loop (:meth:`HostLoop.serve`
blocks the agent's thread meanwhile). One wake-up of the selector reads every socket with fresh datagrams
(pymavlink, the agent's own :class:`VehicleLink`), runs each of those agents' :meth:`Agent.tick` (the same phase
logic as on its own thread), then evaluates the law steps they posted in one batched call and sends their setpoints
(:class:`host_batch.TickBatch`). Every ``poll_s`` it also ticks the agents whose link stayed silent (link-loss
watch, heartbeats, stop flag), as an agent's own loop does after its POLL_S wait. An agent is handed back to its
thread (:class:`ticking.Handback`) for anything that may wait on the vehicle: leaving READY/FORMATION (offboard
entry after a link loss, an exit code), a reboot, a stop, or a failure of its tick (re-raised on its thread).

What it saves: the thread per agent woke on its own datagrams, took the GIL, and waited for the others' law steps
(docs/agent.md "Speed"); here nothing hands over between threads on the hot path.
"""

from __future__ import annotations

import logging
import os
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from flycam_sitl.apps.agent.host_batch import BatchedSetpoints, TickBatch
from flycam_sitl.apps.agent.ticking import Handback, TickRun, steady
from flycam_sitl.core.formation import FormationParams

if TYPE_CHECKING:
    from flycam_sitl.apps.agent.agent import Agent

log = logging.getLogger("flycam_sitl.agent.host")

DRAIN_ROUNDS = 4  # looks for more datagrams before a wake-up's law steps run (none waits)
BATCH_WINDOW_S = 0.005  # wall s: the longest a posted law step waits for the others of its wake-up
#: environment variable naming a directory: the I/O loop runs under cProfile and writes host-loop-PID.prof there
PROFILE_ENV = "FLYCAM_SITL_PROFILE_DIR"
POLL_S = 0.05  # wall s between ticks of the agents whose link stayed silent (an agent's own loop: agent.POLL_S)


@dataclass(eq=False)
class _Served:
    agent: Agent
    run: TickRun
    done: threading.Event = field(default_factory=threading.Event)  # set when handed back
    seen: float = 0.0  # wall time of its last tick on the loop


class HostLoop:
    """The I/O loop of one host; :meth:`start` it, :meth:`close` it after the agents' threads."""

    def __init__(self, params: FormationParams, poll_s: float = POLL_S) -> None:
        self.batch = TickBatch(params)
        self.poll_s = poll_s
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()  # a local pair: wakes the selector for a new agent
        self._wake_r.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        self._lock = threading.Lock()
        self._incoming: list[_Served] = []
        self._served: dict[int, _Served] = {}  # by agent id
        self._closed = False
        self._thread: threading.Thread | None = None
        self.wakeups = 0  # selector wake-ups that ticked at least one agent

    def start(self) -> HostLoop:
        self._thread = threading.Thread(target=self._run, name="host-loop", daemon=True)
        self._thread.start()
        return self

    def serve(self, agent: Agent, run: TickRun) -> None:
        """Tick ``agent`` on this loop until it is handed back (``run.handback``); called on the agent's thread. A
        closed loop detaches the agent (``agent.loop = None``): it ticks on its own thread from then on."""
        s = _Served(agent, run)
        run.handback, run.error = Handback.NONE, None
        with self._lock:
            closed = self._closed
            if not closed:
                self._incoming.append(s)
        if closed:
            agent.loop, run.handback = None, Handback.CLOSED
            return
        self._wake_w.send(b"\0")
        s.done.wait()
        if run.handback is Handback.CLOSED:
            agent.loop = None

    def close(self) -> None:
        """Stop the loop; agents it still serves are handed back (they go on on their own threads)."""
        with self._lock:
            self._closed = True
        self._wake_w.send(b"\0")
        if self._thread is not None:
            self._thread.join(5.0)
        self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    # ----------------------------------------------------------------- loop
    def _run(self) -> None:
        out = os.environ.get(PROFILE_ENV)
        if not out:
            self._serve()
            return
        import cProfile

        # this thread's calls only (the host's hot path, docs/agent.md "Speed"), in its CPU time: on a loaded machine
        # wall times are mostly waits for a core
        prof = cProfile.Profile(time.thread_time)
        try:
            prof.runcall(self._serve)
        finally:
            path = Path(out) / f"host-loop-{os.getpid()}.prof"
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                prof.dump_stats(path)
                log.info("host: the I/O loop's profile is in %s", path)
            except OSError as exc:
                log.warning("host: cannot write the I/O loop's profile to %s: %s", path, exc)

    def _serve(self) -> None:
        next_sweep = 0.0
        try:
            while not self._closed:
                events = self._sel.select(self.poll_s)
                self._take_incoming()
                now = time.monotonic()
                due = [key.data for key, _ in events if key.data is not None]
                if now >= next_sweep:  # and the agents silent for poll_s (an agent's own loop: after its wait)
                    seen = {id(s) for s in due}
                    due += [s for s in self._served.values() if now - s.seen >= self.poll_s and id(s) not in seen]
                    next_sweep = now + self.poll_s
                    for s in list(self._served.values()):  # a stop flag set meanwhile (signal)
                        if not steady(s.agent, s.run):
                            self._give_back(s, Handback.PHASE)
                if due:
                    self._pass(due)
        except Exception:  # a bug of the loop itself: every agent goes on on its own thread
            log.exception("host: the I/O loop failed; its agents go on on their own threads")
            with self._lock:
                self._closed = True
        finally:
            self._take_incoming()
            for s in list(self._served.values()):
                self._give_back(s, Handback.CLOSED)

    def _take_incoming(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except BlockingIOError:
            pass
        with self._lock:
            incoming, self._incoming = self._incoming, []
        for s in incoming:
            fd = s.run.link.fileno()
            try:
                if fd is None:
                    raise ValueError("its link has no socket to select on")
                self._sel.register(fd, selectors.EVENT_READ, s)
            except (ValueError, KeyError, OSError) as exc:
                s.run.error, s.run.handback = exc, Handback.FAILED
                s.done.set()  # its thread re-raises it
                continue
            self._served[s.agent.cfg.agent_id] = s
            sp = s.agent.setpoints
            if isinstance(sp, BatchedSetpoints):
                sp.batch = self.batch

    def _pass(self, due: list[_Served]) -> None:
        """Read and tick ``due`` and those whose datagrams came meanwhile (the fleet sends a frame's telemetry of
        all vehicles together: they come while the first are ticked; up to DRAIN_ROUNDS looks, none waits), each
        agent once per pass; run their batched law steps at the end, or as soon as the first posted step waited
        BATCH_WINDOW_S (a loaded machine: no setpoint waits for a whole pass); hand back those that left."""
        self.wakeups += 1
        ticked: dict[int, _Served] = {}
        first_post = 0.0
        for _ in range(DRAIN_ROUNDS):
            for s in due:
                if id(s) in ticked:
                    continue  # its next datagram already: the next pass ticks it (an agent once per pass)
                ticked[id(s)] = s
                self._tick(s)
                if len(self.batch) and not first_post:
                    first_post = time.monotonic()
                elif first_post and time.monotonic() - first_post > BATCH_WINDOW_S:
                    self._run_batch()
                    first_post = 0.0
            due = [key.data for key, _ in self._sel.select(0.0) if key.data is not None and id(key.data) not in ticked]
            if not due:
                break
        self._run_batch()
        for s in ticked.values():
            if s.run.handback is not Handback.NONE:
                self._give_back(s, s.run.handback)
            elif not steady(s.agent, s.run):
                self._give_back(s, Handback.PHASE)

    def _run_batch(self) -> None:
        for key, failure in self.batch.run().items():
            run = self._served[key].run
            run.error, run.handback = failure, Handback.FAILED

    @staticmethod
    def _tick(s: _Served) -> None:
        if s.run.handback is not Handback.NONE or not steady(s.agent, s.run):
            return  # failed, or left the steady phases earlier in this pass (or a sweep): handed back at its end
        try:
            s.run.link.poll(0.0)
            s.seen = time.monotonic()
            s.agent.tick(s.run, s.seen, hosted=True)
        except Exception as exc:  # noqa: BLE001 - this agent's failure; its thread re-raises it
            s.run.error, s.run.handback = exc, Handback.FAILED

    def _give_back(self, s: _Served, why: Handback) -> None:
        if self._served.get(s.agent.cfg.agent_id) is not s:
            return  # already given back (its thread may be serving a new run of it)
        del self._served[s.agent.cfg.agent_id]
        fd = s.run.link.fileno()
        if fd is not None:
            try:
                self._sel.unregister(fd)
            except (KeyError, ValueError):
                pass
        sp = s.agent.setpoints
        if isinstance(sp, BatchedSetpoints):
            sp.batch = None
        s.run.handback = why
        s.done.set()
