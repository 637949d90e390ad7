"""fly's zenoh router: ``flycam-sitl router`` as a child of fly on a free loopback port, its config in
DIR/router.json5 (listen on that port only, connect nowhere, multicast scouting off), its log in DIR/logs/router.log.

Every other process of the run, fly's own session included, is a client of it (DIR/zenoh.json5). A router that dies
is started again on the same port by the runner (clients reconnect by themselves: zenoh retries its connect
endpoints); at the start, a port taken between the search and the router's bind is searched again."""

from __future__ import annotations

import time
from pathlib import Path

from flycam_sitl.adapters.zenoh_bus import session
from flycam_sitl.apps.mission_run.children import Child, Crew, log_tail

NAME = "router"
READY_LINE = "router ready"  # what `flycam-sitl router` prints once its session listens
PORT_ATTEMPTS = 3  # router starts at fly's start, each on a new free port, while the port was taken


def start(crew: Crew, out: Path) -> tuple[Child, str]:
    """A router child on a new free port (not waited for: :func:`wait_ready`); returns it and its endpoint."""
    endpoint = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    cfg = session.write_router_config(out / "router.json5", endpoint)
    old = crew.named(NAME)  # a start on another port goes in the dead one's place
    child = Child(NAME, ["router", "--zenoh", str(cfg), "--log-level", "WARNING"], out / "logs" / "router.log",
                  append=old is not None)  # fmt: skip
    return crew.place(child, old), endpoint


def ready(child: Child) -> bool:
    try:
        return READY_LINE in child.log_path.read_text(errors="replace")
    except OSError:
        return False


def wait_ready(crew: Crew, child: Child, endpoint: str, out: Path, timeout_s: float) -> tuple[Child, str]:
    """Wait (at most ``timeout_s`` of wall time per attempt) until the router says it listens; one that exited first
    is started again on a new port (at most PORT_ATTEMPTS starts in all). Returns the ready router and its endpoint;
    RuntimeError (its own last log lines) when none got ready."""
    for attempt in range(1, PORT_ATTEMPTS + 1):
        deadline = time.monotonic() + timeout_s
        while child.alive and not ready(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        if ready(child) and child.alive:
            return child, endpoint
        said = log_tail(child.log_path, 3) or ("exited" if not child.alive else f"not ready within {timeout_s:g} s")
        if child.alive or attempt == PORT_ATTEMPTS:
            raise RuntimeError(f"the zenoh router did not start: {said}; see {child.log_path}")
        child.reported = True  # a failed start is not a loss of the run
        child, endpoint = start(crew, out)
    raise AssertionError("unreachable: the last attempt raises")
