"""Free loopback port blocks, so fleets started by `fly`, tests and benchmarks never collide.

The search stays below the kernel's ephemeral range (``/proc/sys/net/ipv4/ip_local_port_range``, 32768.. on Linux)
when the block fits there: a port found free in that range can be handed to any unbound socket's ``sendto`` or
outgoing TCP connection of another process before the fleet binds it (seen as "Address already in use").

A port found free is not bound until the fleet that gets it starts (for `fly`'s SITL process, after its imports:
seconds to a minute on a loaded machine), and another search in that window finds it free too. So every search
hands out **leases**: the ports it returns are written, under a machine-wide lock, into a file of
``<tempdir>/flycam-sitl-ports/`` and other searches of this package avoid them for ``LEASE_S`` seconds. Two `fly`
runs, suites or benchmarks started at once on one machine get disjoint ports. A lease is a hint, not a claim: a
big fleet's ports spread over a wide span (every tenth port of each hundred, four families) and may find no set
that misses every leased port, so after ``STRICT_TRIES`` candidates a search takes any free set; and a process
that does not use leases can take a port. So callers that start a fleet on searched ports retry on "Address
already in use" (``fly``, the testing kit). Where the directory cannot be used the search goes on without leases.
"""

from __future__ import annotations

import contextlib
import os
import random
import socket
import tempfile
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from flycam_sitl.adapters.mavlink.addressing import AddressPlan, check, port_offset, ports_of

_EPHEMERAL_RANGE = "/proc/sys/net/ipv4/ip_local_port_range"
LEASE_S = 120.0  # s another search keeps off the ports a search returned (longer than a fleet takes to bind them)
STRICT_TRIES = 150  # of a search's 200 candidates, those that must avoid every leased port (then: free ports only)
_LEASE_DIR = "flycam-sitl-ports"


def lease_dir() -> Path:
    """Where the machine's port leases live (one ``*.lease`` file per search: its ports, space separated)."""
    return Path(tempfile.gettempdir()) / _LEASE_DIR


@contextlib.contextmanager
def _leases() -> Iterator[tuple[set[int], Callable[[Iterable[int]], None]]]:
    """Under the machine-wide lock: the ports leased by live leases, and a function that leases more. Expired
    leases are removed. Without a usable lease directory (or fcntl): no leases, and leasing does nothing."""
    try:
        import fcntl

        d = lease_dir()
        d.mkdir(mode=0o1777, exist_ok=True)
        lock = open(d / "lock", "a+b")  # noqa: SIM115 - closed by the with below
    except (ImportError, OSError):
        yield set(), lambda _ports: None
        return
    with lock:
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        except OSError:
            yield set(), lambda _ports: None
            return
        taken: set[int] = set()
        now = time.time()
        for f in d.glob("*.lease"):
            try:
                if now - f.stat().st_mtime > LEASE_S:
                    f.unlink()
                    continue
                taken.update(int(w) for w in f.read_text(encoding="ascii").split())
            except (OSError, ValueError):  # gone meanwhile, or not ours to read: not a lease
                continue

        def lease(ports: Iterable[int]) -> None:
            path = d / f"{os.getpid()}-{uuid.uuid4().hex[:12]}.lease"
            with contextlib.suppress(OSError):
                path.write_text(" ".join(str(p) for p in ports), encoding="ascii")

        yield taken, lease


def ephemeral_low(default: int = 32768) -> int:
    """First port of the kernel's ephemeral range (``default``, the Linux default, where it cannot be read)."""
    try:
        with open(_EPHEMERAL_RANGE, encoding="ascii") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return default


def _search_high(span: int, lo: int, hi: int) -> int:
    """``hi`` lowered to the ephemeral range's start when a block of ``span`` ports still fits below it."""
    eph = ephemeral_low()
    return eph if lo + 2 * span < eph < hi else hi


def free_udp_block(n: int, rng: random.Random | None = None, lo: int = 20000, hi: int = 60000) -> int:
    """First port of ``n`` consecutive UDP ports on 127.0.0.1 that are free right now and leased by no other search
    (they are leased for ``LEASE_S``)."""
    rng = rng or random.Random()
    hi = _search_high(n, lo, hi)
    with _leases() as (taken, lease):
        for k in range(200):
            base = rng.randrange(lo, hi - n)
            if k < STRICT_TRIES and not taken.isdisjoint(range(base, base + n)):
                continue
            socks = []
            try:
                for i in range(n):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    socks.append(s)
                    s.bind(("127.0.0.1", base + i))
            except OSError:
                continue
            finally:
                for s in socks:
                    s.close()
            lease(range(base, base + n))
            return base
    raise OSError(f"no block of {n} free UDP ports on 127.0.0.1")


def free_address_plan(n: int, rng: random.Random | None = None, lo: int = 20000, hi: int = 60000,
                      sysid_base: int = 1) -> AddressPlan:  # fmt: skip
    """Bases for a fleet of ``n`` vehicles whose every port (addressing rule) is free on 127.0.0.1 right now and
    leased by no other search; the ports are leased for ``LEASE_S``.

    The four families keep the default layout's distances modulo 100 (API port +0, GCS ports +10, GCS sockets +30,
    API sockets +40 from ``base_port``), so they never collide with each other."""
    rng = rng or random.Random()
    span = port_offset(n - 1) + 50
    hi = _search_high(span, lo, hi)
    with _leases() as (taken, lease):
        for k in range(200):
            a = rng.randrange(lo, hi - span)
            plan = AddressPlan(sysid_base=sysid_base, base_port=a, api_local_base=a + 40, gcs_port=a + 10,
                               gcs_local_base=a + 30)  # fmt: skip
            ports = [port for port, _ in ports_of(n, plan)]
            leased = k < STRICT_TRIES and not taken.isdisjoint(ports)
            if not check(n, plan) and not leased and all(_free(port) for port in ports):
                lease(ports)
                return plan
    raise OSError(f"no free set of UDP ports for {n} vehicles on 127.0.0.1")


def _free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True
