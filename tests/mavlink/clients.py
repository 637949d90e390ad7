"""The test side of the real-client tests (*_clients.py): a one-vehicle fleet on free ports, a client script of this
directory run as a subprocess whose last JSON line is its result, and MAVProxy's parameter download."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sitl_gcs import fleet_ports

from flycam_sitl.adapters.zenoh_bus.session import free_tcp_port
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.testing.waiting import PATIENCE

HERE = Path(__file__).resolve().parent

__all__ = ["HERE", "free_tcp_port", "mavproxy_param_fetch", "run_client", "vehicles"]


@contextmanager
def vehicles(n: int = 1, speed: float = 2.0, **config: Any) -> Iterator[tuple[Fleet, int]]:
    """A started in-process fleet of ``n`` vehicles on free ports: (fleet, vehicle 0's API port, where a client
    listens with udpin)."""
    ports = fleet_ports(n)
    with Fleet(FleetConfig(vehicles=n, speed=speed, **ports, **config)) as fleet:
        yield fleet, ports["base_port"]


def run_client(script: str, *args: object, timeout: float = 120) -> dict[str, Any]:
    """Run ``python SCRIPT ARGS...`` from this directory (for at most ``timeout`` s stretched by PATIENCE); its last
    stdout line starting with "{", decoded."""
    out = subprocess.run([sys.executable, script, *map(str, args)], capture_output=True, text=True,
                         timeout=PATIENCE * timeout,
                         cwd=HERE)  # fmt: skip
    lines = [x for x in out.stdout.splitlines() if x.startswith("{")]
    assert out.returncode == 0 and lines, f"client failed ({out.returncode}): {out.stdout[-2000:]} {out.stderr[-2000:]}"
    result: dict[str, Any] = json.loads(lines[-1])
    return result


def mavproxy_param_fetch(master_port: int, state_dir: Path, timeout: float = 60.0) -> str:
    """Run unmodified MAVProxy on udpin MASTER_PORT with ``param fetch`` until it reports "Received N parameters"
    (it keeps running: stopped then); everything it printed. It saves the parameters to STATE_DIR/mav.parm."""
    cmd = ["mavproxy.py", f"--master=udpin:127.0.0.1:{master_port}", "--non-interactive",
           f"--state-basedir={state_dir}", "--cmd=param fetch"]  # fmt: skip
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=state_dir,
                            stdin=subprocess.DEVNULL, env=env)  # fmt: skip
    lines: list[str] = []
    timer = threading.Timer(timeout, proc.kill)
    timer.start()
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "parameters" in line and "Received" in line:
                break
    finally:
        timer.cancel()
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return "".join(lines)
