"""``fly`` is safe by default (issue 11, section 2): every socket of its whole process tree (the fleet, the router,
the target, the agents) is bound to 127.0.0.1 - nothing listens on another interface or on the wildcard address."""

from __future__ import annotations

import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import psutil
import pytest

ROOT = Path(__file__).resolve().parents[1]
N = 6  # cameras of fc6_straight


def _sockets(root: psutil.Process) -> list[tuple[str, str, str, int]]:
    """(process's sub-command, kind, local address, port) of every bound inet socket of ``root`` and its children."""
    out = []
    for proc in [root, *root.children(recursive=True)]:
        try:
            argv = proc.cmdline()
            conns = proc.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
        role = argv[3] if len(argv) > 3 and argv[1:3] == ["-m", "flycam_sitl"] else " ".join(argv[:3])
        for c in conns:
            if c.laddr:  # unbound sockets have no address and receive nothing
                kind = "tcp-listen" if c.status == psutil.CONN_LISTEN else ("udp" if c.type == 2 else "tcp")
                out.append((role, kind, c.laddr.ip, c.laddr.port))
    return out


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_every_socket_of_fly_is_on_loopback(tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "flycam_sitl", "fly", str(ROOT / "mission" / "fc6_straight.toml"),
                             "--out", str(tmp_path / "out"), "--duration", "6", "--speed", "2", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    seen: dict[tuple[str, str], set[tuple[str, int]]] = defaultdict(set)
    try:
        root = psutil.Process(proc.pid)
        while proc.poll() is None:
            for role, kind, ip, port in _sockets(root):
                seen[(role, kind)].add((ip, port))
            time.sleep(0.3)
        out = proc.communicate(timeout=30)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out[-2000:]
    addresses = {ip for socks in seen.values() for ip, _ in socks}
    assert addresses == {"127.0.0.1"}, {k: sorted(v) for k, v in seen.items() if any(ip != "127.0.0.1" for ip, _ in v)}
    # and the watch saw what fly runs: the router listening, 2 links per vehicle, one per agent, the target's clock
    counts = {k: len(v) for k, v in seen.items()}
    assert counts.get(("fly", "tcp-listen"), 0) == 1, counts
    assert counts.get(("sitl", "udp"), 0) == 2 * N, counts
    assert counts.get(("agent", "udp"), 0) == N, counts
    assert counts.get(("target", "udp"), 0) >= 1, counts
