"""Where vehicle i of a fleet lives: its MAVLink network (block), system id and UDP ports. The one rule.

MAVLink system ids are one byte, so a fleet of more than 250 vehicles is split into **blocks** of up to 250
vehicles; each block is its own MAVLink network with its own GCS port:

- block ``b = i // 250``; system id ``sysid_base + i % 250`` (so ids repeat from block to block);
- GCS link: sends to ``gcs_port + b`` (one ground station per block sees at most 250 distinct systems);
- ports of vehicle i use the port offset ``p(i) = 100 * (i // 10) + i % 10`` (= i for the first 10 vehicles):
  API link binds ``api_local_base + p`` and sends to ``base_port + p``, GCS link binds ``gcs_local_base + p``.

With PX4's bases (14540, 14580, 18570, GCS 14550) the first ten vehicles get exactly the ports of PX4 SITL
instances 0..9 (the only ones PX4 gives distinct API ports), and every further group of ten repeats that layout
100 ports higher. The port families then differ modulo 100 (API 40-49, GCS 50-53, GCS local 70-79, API local 80-89),
so no two ports of a fleet of 1000 vehicles collide; ``check`` verifies any other choice of bases.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

BLOCK_SIZE = 250  # vehicles per MAVLink network (sysids sysid_base .. sysid_base + 249)
PORT_GROUP = 10  # vehicles per port window (PX4's instances 0..9)
PORT_STRIDE = 100  # ports from one window to the next
MAX_VEHICLES = 1000
MAX_SYSID = 255


class AddressFields(Protocol):
    """What the rule reads (FleetConfig and AddressPlan both have these fields)."""

    @property
    def sysid_base(self) -> int: ...
    @property
    def base_port(self) -> int: ...
    @property
    def api_local_base(self) -> int: ...
    @property
    def gcs_port(self) -> int: ...
    @property
    def gcs_local_base(self) -> int: ...


@dataclass(frozen=True)
class AddressPlan:
    """The rule's parameters without a whole fleet configuration (defaults = PX4's ports, sysids from 1)."""

    sysid_base: int = 1
    base_port: int = 14540  # vehicle i's API link sends to base_port + p(i)
    api_local_base: int = 14580  # ... and binds api_local_base + p(i)
    gcs_port: int = 14550  # block b's GCS links send to gcs_port + b; 0 = no GCS links
    gcs_local_base: int = 18570  # vehicle i's GCS link binds gcs_local_base + p(i)


class VehicleAddress(NamedTuple):
    block: int
    sysid: int
    api_port: int  # where the API link sends (a client listens there: udpin:127.0.0.1:api_port)
    gcs_port: int  # where the GCS link sends (the block's ground station); 0 = no GCS link
    api_local: int  # the vehicle's API socket (udpout:HOST:api_local reaches it)
    gcs_local: int  # the vehicle's GCS socket; 0 = no GCS link


def port_offset(i: int) -> int:
    """p(i): i for i < 10, then 100 ports further for every further group of ten."""
    return PORT_STRIDE * (i // PORT_GROUP) + i % PORT_GROUP


def block_of(i: int) -> int:
    return i // BLOCK_SIZE


def sysid_of(i: int, sysid_base: int = 1) -> int:
    return sysid_base + i % BLOCK_SIZE


def blocks(n: int) -> int:
    """Number of MAVLink networks of a fleet of n vehicles."""
    return (n + BLOCK_SIZE - 1) // BLOCK_SIZE


def vehicle_address(i: int, cfg: AddressFields) -> VehicleAddress:
    """Block, sysid and ports of vehicle i (0-based) under the rule of the module doc."""
    p = port_offset(i)
    b = block_of(i)
    gcs = cfg.gcs_port + b if cfg.gcs_port else 0
    gcs_local = cfg.gcs_local_base + p if cfg.gcs_port else 0
    return VehicleAddress(b, sysid_of(i, cfg.sysid_base), cfg.base_port + p, gcs, cfg.api_local_base + p, gcs_local)


def check(n: int, cfg: AddressFields) -> list[str]:
    """Problems (one text each) of a fleet of n vehicles under cfg: sysids beyond 1..255, ports beyond 1..65535,
    two sockets of the fleet (or a GCS port) on the same port. Empty when the fleet can start."""
    if not 1 <= n <= MAX_VEHICLES:
        return [f"vehicles: must be 1..{MAX_VEHICLES}, got {n}"]
    p: list[str] = []
    top = cfg.sysid_base + min(n, BLOCK_SIZE) - 1
    if cfg.sysid_base < 1 or top > MAX_SYSID:
        most = MAX_SYSID - min(n, BLOCK_SIZE) + 1
        p.append(f"sysid_base {cfg.sysid_base}: sysids {cfg.sysid_base}..{top} leave 1..{MAX_SYSID} "
                 f"(with {n} vehicles the base must be 1..{most})")  # fmt: skip
    last = port_offset(n - 1)
    families = [("base_port", cfg.base_port), ("api_local_base", cfg.api_local_base)]
    if cfg.gcs_port:
        families.append(("gcs_local_base", cfg.gcs_local_base))
        if not 1 <= cfg.gcs_port <= 65535 - blocks(n) + 1:
            p.append(f"gcs_port: GCS ports {cfg.gcs_port}..{cfg.gcs_port + blocks(n) - 1} outside 1..65535")
    for name, base in families:
        if not (1 <= base and base + last <= 65535):
            p.append(f"{name}: ports {base}..{base + last} outside 1..65535")
    if not p:
        p.extend(_collisions(n, cfg))
    return p


def ports_of(n: int, cfg: AddressFields) -> list[tuple[int, str]]:
    """Every port a fleet of n vehicles uses on its host (its sockets and the ports it sends to), with its role."""
    out: list[tuple[int, str]] = []
    for i in range(n):
        a = vehicle_address(i, cfg)
        out += [(a.api_port, f"vehicle {i}'s API port"), (a.api_local, f"vehicle {i}'s API socket")]
        if a.gcs_port:
            out.append((a.gcs_local, f"vehicle {i}'s GCS socket"))
            if i % BLOCK_SIZE == 0:
                out.append((a.gcs_port, f"block {a.block}'s GCS port"))
    return out


def _collisions(n: int, cfg: AddressFields) -> list[str]:
    owner: dict[int, str] = {}
    for port, what in ports_of(n, cfg):
        if port in owner:
            return [f"ports collide: {what} {port} is also {owner[port]} (choose other bases)"]
        owner[port] = what
    return []


def rule_text(cfg: AddressFields, bind: str = "127.0.0.1", remote: str = "127.0.0.1") -> str:
    """The rule in one line, with the fleet's numbers."""
    s = (f"address rule: vehicle i -> block b = i // {BLOCK_SIZE}, sysid {cfg.sysid_base} + i % {BLOCK_SIZE}, "
         f"p = 100 * (i // 10) + i % 10, api {bind}:{cfg.api_local_base}+p -> {remote}:{cfg.base_port}+p")
    if cfg.gcs_port:
        s += f", gcs {bind}:{cfg.gcs_local_base}+p -> {remote}:{cfg.gcs_port}+b"
    return s


def vehicle_line(i: int, cfg: AddressFields, bind: str = "127.0.0.1", remote: str = "127.0.0.1") -> str:
    a = vehicle_address(i, cfg)
    s = f"vehicle {i}: sysid {a.sysid} compid 1 block {a.block} api {bind}:{a.api_local} -> {remote}:{a.api_port}"
    if a.gcs_port:
        s += f" gcs {bind}:{a.gcs_local} -> {remote}:{a.gcs_port}"
    return s


def block_line(b: int, n: int, cfg: AddressFields, remote: str = "127.0.0.1", start: int = 0) -> str:
    """Block b of the vehicles start .. n - 1."""
    i0, i1 = max(start, b * BLOCK_SIZE), min(n, (b + 1) * BLOCK_SIZE) - 1
    first, last = vehicle_address(i0, cfg), vehicle_address(i1, cfg)
    s = (f"block {b}: vehicles {i0}..{i1} sysid {first.sysid}..{last.sysid} "
         f"api -> {remote}:{first.api_port}..{last.api_port}")  # fmt: skip
    if first.gcs_port:
        s += f" gcs -> {remote}:{first.gcs_port}"
    return s


def describe(n: int, cfg: AddressFields, bind: str = "127.0.0.1", remote: str = "127.0.0.1",
             per_vehicle_up_to: int = 20, first: int = 0) -> list[str]:  # fmt: skip
    """The start-up lines of a fleet of n vehicles (vehicles first .. first + n - 1 of a larger one): the rule,
    then one line per vehicle (small fleets) or per block."""
    lines = [rule_text(cfg, bind, remote)]
    end = first + n
    if n <= per_vehicle_up_to:
        lines += [vehicle_line(i, cfg, bind, remote) for i in range(first, end)]
    else:
        lines += [block_line(b, end, cfg, remote, first) for b in range(block_of(first), blocks(end))]
    return lines
