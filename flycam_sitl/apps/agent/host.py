"""A multi-agent host: several formation agents in one process, sharing ONE zenoh session.

Each hosted agent is the stand-alone :class:`Agent`: its own MAVLink link, its own phases, neighbour table,
publisher and liveliness token, so it publishes exactly what a stand-alone agent publishes and the two kinds
interoperate on the same keys. It starts on its own thread (the start-up's commands wait for their acknowledgements)
and flies READY/FORMATION on the host's ONE I/O loop (:class:`host_loop.HostLoop`: one selector over the flying
agents' sockets, their ticks in turn, the law steps of a wake-up in one batched call, row for row identical to each
agent's own call: :mod:`host_batch`). What is shared besides is the session and one subscription per cell
(:class:`SharedFeeds`): zenoh-python's per-sample receive path is paid once per sample and host instead of once per
sample and agent process.

SIGTERM/SIGINT stop every agent (each hands its vehicle to Hold, as a stand-alone agent does); agents still looking
for their vehicle are abandoned. Killing the process (SIGKILL) closes the session's transport: the router withdraws
every hosted agent's liveliness token at once. Exit code: the largest of the agents' codes (phases.ExitCode; 0 when
all are done).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from flycam_sitl.apps import stopping as stop_signals
from flycam_sitl.apps.agent.agent import Agent, AgentConfig
from flycam_sitl.apps.agent.host_batch import BatchedSetpoints
from flycam_sitl.apps.agent.host_loop import HostLoop
from flycam_sitl.apps.agent.phases import ExitCode
from flycam_sitl.apps.agent.shared_bus import SharedFeeds

log = logging.getLogger("flycam_sitl.agent.host")

STOP_GRACE_S = 10.0  # after SIGTERM, wait this long for flying agents to command Hold


def _run_one(agent: Agent, codes: dict[int, int]) -> None:
    i = agent.cfg.agent_id
    try:
        codes[i] = agent.run(handle_signals=False)
    except (TimeoutError, ConnectionError) as exc:
        log.error("agent %d: %s", i, exc)
        codes[i] = ExitCode.ERROR
    except Exception:  # one agent's failure must not take the others down
        log.exception("agent %d: failed", i)
        codes[i] = ExitCode.ERROR
    log.info("agent %d: finished with code %d (%s)", i, codes[i], ExitCode(codes[i]).name)


def run_host(cfgs: list[AgentConfig], z: Any, fleet: str) -> int:
    """Run the agents ``cfgs`` (same fleet) on the open session ``z`` until all are done or a signal stops them."""
    feeds = SharedFeeds([c.agent_id for c in cfgs], rho=cfgs[0].mission.law.rho)
    agents = [Agent(c, z, feeds) for c in cfgs]
    loop = HostLoop(cfgs[0].mission.law)  # READY/FORMATION of every hosted agent, one batched law call per wake-up
    for a in agents:
        a.setpoints = BatchedSetpoints.like(a.setpoints, a.cfg.agent_id)
        a.loop = loop
    codes: dict[int, int] = {}
    stopping = threading.Event()

    def on_signal(_signum: int) -> None:
        stopping.set()
        for a in agents:
            a.stop = True

    stop_signals.on_stop(on_signal)  # the first SIGINT/SIGTERM stops every agent; later ones are noted only
    log.info("host: %d agents %s on one zenoh session and one I/O loop", len(agents),
             [c.agent_id for c in cfgs])  # fmt: skip
    with feeds.attached(z, fleet, mover=True):  # the loop never waits on zenoh's declares
        loop.start()
        threads = [threading.Thread(target=_run_one, args=(a, codes), name=f"agent{a.cfg.agent_id}", daemon=True)
                   for a in agents]  # fmt: skip
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads) and not stopping.is_set():
            stopping.wait(0.2)
        if stopping.is_set():
            deadline = time.monotonic() + STOP_GRACE_S
            for a, t in zip(agents, threads, strict=True):
                if a._ticking:  # flying (or taking off): let it command Hold
                    t.join(max(0.0, deadline - time.monotonic()))
                if t.is_alive():
                    log.warning("agent %d: abandoned (%s)", a.cfg.agent_id,
                                "still connecting" if not a._ticking else "no exit within the grace period")
                    codes.setdefault(a.cfg.agent_id, ExitCode.OK if not a._ticking else ExitCode.ERROR)
    loop.close()
    log.info("host: %d law steps in %d batched calls, %d loop wake-ups", loop.batch.rows, loop.batch.calls,
             loop.wakeups)  # fmt: skip
    return max(codes.values(), default=0)
