"""``flycam-sitl router`` routes between clients and exits cleanly on SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import zenoh
from proc_helpers import PATIENCE

from flycam_sitl.adapters.zenoh_bus import session


def test_router_subcommand_routes_and_stops() -> None:
    ep = f"tcp/127.0.0.1:{session.free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "router", "--listen", ep],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "router ready"
        got: list[bytes] = []
        with zenoh.open(session.client_config(ep)) as a, zenoh.open(session.client_config(ep)) as b:
            sub = b.declare_subscriber("flycam/r/target/state", lambda s: got.append(s.payload.to_bytes()))
            end = time.monotonic() + PATIENCE * 5
            while not got and time.monotonic() < end:
                a.put("flycam/r/target/state", b"x")
                time.sleep(0.05)
            sub.undeclare()
        assert got and got[0] == b"x"
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""
