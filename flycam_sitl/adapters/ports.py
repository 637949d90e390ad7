"""Free loopback port blocks, so fleets started by `fly`, tests and benchmarks never collide.

The search stays below the kernel's ephemeral range (``/proc/sys/net/ipv4/ip_local_port_range``, 32768.. on Linux)
when the block fits there: a port found free in that range can be handed to any unbound socket's ``sendto`` or
outgoing TCP connection of another process before the fleet binds it (seen as "Address already in use").
"""

from __future__ import annotations

import random
import socket

from flycam_sitl.adapters.mavlink.addressing import AddressPlan, check, port_offset, ports_of

_EPHEMERAL_RANGE = "/proc/sys/net/ipv4/ip_local_port_range"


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
    """First port of ``n`` consecutive UDP ports on 127.0.0.1 that are free right now."""
    rng = rng or random.Random()
    hi = _search_high(n, lo, hi)
    for _ in range(200):
        base = rng.randrange(lo, hi - n)
        socks = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise OSError(f"no block of {n} free UDP ports on 127.0.0.1")


def free_address_plan(n: int, rng: random.Random | None = None, lo: int = 20000, hi: int = 60000,
                      sysid_base: int = 1) -> AddressPlan:  # fmt: skip
    """Bases for a fleet of ``n`` vehicles whose every port (addressing rule) is free on 127.0.0.1 right now.

    The four families keep the default layout's distances modulo 100 (API port +0, GCS ports +10, GCS sockets +30,
    API sockets +40 from ``base_port``), so they never collide with each other."""
    rng = rng or random.Random()
    span = port_offset(n - 1) + 50
    hi = _search_high(span, lo, hi)
    for _ in range(200):
        a = rng.randrange(lo, hi - span)
        plan = AddressPlan(sysid_base=sysid_base, base_port=a, api_local_base=a + 40, gcs_port=a + 10,
                           gcs_local_base=a + 30)  # fmt: skip
        if not check(n, plan) and all(_free(port) for port, _ in ports_of(n, plan)):
            return plan
    raise OSError(f"no free set of UDP ports for {n} vehicles on 127.0.0.1")


def _free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True
