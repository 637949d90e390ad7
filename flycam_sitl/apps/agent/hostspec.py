"""Command-line values of a multi-agent host: id lists and per-agent values (templates or lists).

``--id`` takes one id (``3``), a range (``0-11``) or a comma list of both (``0,2,5-7``); ids are unique and sorted as
given. A per-agent value (``--mavlink``, ``--sysid``) is either

- one value containing no ``{``: used as is (only allowed for a single agent for ``--mavlink``);
- a template with one placeholder ``{T}``, ``{B+T}`` or ``{T+B}`` (B an integer), where T is ``i`` (the agent id),
  ``i%M`` (i modulo an integer M) or ``p(i)`` (the fleet's port offset of vehicle i, addressing.port_offset), e.g.
  ``udpin:127.0.0.1:{14540+p(i)}`` (the API port of the fleet's vehicle i, = 14540 + i below 10) and
  ``{1+i%250}`` (its sysid: blocks of 250 vehicles); ``{14540+i}`` and ``{1+i}`` still mean what they say;
- a comma list with exactly one entry per id, in the order of ``--id`` (``udpin:127.0.0.1:14540,udpin:...``).

:func:`host_from_args` is the one place a command line becomes the typed :class:`AgentHost` that an agent file
(``--config FILE``, :mod:`flycam_sitl.adapters.config.agents`) also loads into.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flycam_sitl.adapters.config.agents import AgentHost, AgentSettings, SetpointKind
from flycam_sitl.adapters.mavlink.addressing import port_offset

MAX_ID = 65535
MAX_AGENTS = 256
_PLACEHOLDER = re.compile(r"\{([^{}]*)\}")
_EXPR = re.compile(r"^\s*(?:(-?\d+)\s*\+\s*)?(i\s*%\s*(\d+)|p\(i\)|i)\s*(?:\+\s*(-?\d+))?\s*$")
_FORMS = "{i}, {B+i}, {i+B}, {B+i%M} or {B+p(i)} with integers B, M"


def parse_ids(text: str) -> tuple[int, ...]:
    """``"3"``, ``"0-11"`` or ``"0,2,5-7"`` -> a tuple of unique ids; ArgumentTypeError names the problem."""
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d{1,5})(?:-(\d{1,5}))?", part)
        if m is None:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an id, a range A-B or a comma list of them")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise argparse.ArgumentTypeError(f"{text!r}: range {part} is empty")
        if hi > MAX_ID:
            raise argparse.ArgumentTypeError(f"{text!r}: ids must be within 0..{MAX_ID}")
        ids.extend(range(lo, hi + 1))
        if len(ids) > MAX_AGENTS:
            raise argparse.ArgumentTypeError(f"{text!r}: at most {MAX_AGENTS} agents per host")
    if len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"{text!r}: an id appears twice")
    return tuple(ids)


@dataclass(frozen=True)
class PerAgent:
    """A per-agent string value: a template with one ``{...}`` placeholder, a comma list, or one plain value."""

    text: str
    template: bool
    items: tuple[str, ...]

    def expand(self, ids: tuple[int, ...], what: str) -> list[str]:
        """One value per id; ValueError (naming ``what``) if a list does not have one entry per id."""
        if self.template:
            return [_substitute(self.text, i) for i in ids]
        if len(self.items) == 1 and len(ids) == 1:
            return [self.items[0]]
        if len(self.items) != len(ids):
            raise ValueError(f"{what} {self.text!r}: {len(self.items)} value(s) for {len(ids)} agents "
                             f"(give one per id, comma-separated, or a template such as {{14540+i}})")  # fmt: skip
        return list(self.items)


def _substitute(text: str, agent_id: int) -> str:
    def repl(m: re.Match[str]) -> str:
        e = _EXPR.match(m.group(1))
        assert e is not None  # checked by per_agent()
        term, modulus = e.group(2), e.group(3)
        if modulus is not None:
            value = agent_id % int(modulus)
        elif term.startswith("p"):
            value = port_offset(agent_id)
        else:
            value = agent_id
        return str(int(e.group(1) or 0) + value + int(e.group(4) or 0))

    return _PLACEHOLDER.sub(repl, text)


def per_agent(what: str, single_ok: bool = True, split_commas: bool = True) -> Callable[[str], PerAgent]:
    """An argparse type for a per-agent value (see the module doc). ``split_commas=False`` for values that may
    contain commas themselves (a serial URL ``/dev/ttyACM0,921600`` is one value unless it is a list of URLs)."""

    def parse(text: str) -> PerAgent:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"{what}: empty value")
        if "{" in text or "}" in text:
            holes = _PLACEHOLDER.findall(text)
            if len(holes) != 1 or text.count("{") != 1 or text.count("}") != 1:
                raise argparse.ArgumentTypeError(f"{text!r}: a template needs exactly one placeholder: {_FORMS}")
            e = _EXPR.match(holes[0])
            if e is None or (e.group(1) is not None and e.group(4) is not None) or int(e.group(3) or 1) == 0:
                raise argparse.ArgumentTypeError(f"{text!r}: placeholder {{{holes[0]}}} must be {_FORMS}")
            return PerAgent(text, True, ())
        items = tuple(s.strip() for s in text.split(",")) if split_commas else (text,)
        if any(not s for s in items):
            raise argparse.ArgumentTypeError(f"{text!r}: empty entry in the list")
        return PerAgent(text, False, items)

    return parse


def mavlink_urls(spec: PerAgent | str, ids: tuple[int, ...]) -> list[str]:
    """Per-agent MAVLink URLs. A single URL is one agent's, even with a comma (``/dev/ttyACM0,921600``)."""
    if isinstance(spec, str):
        try:
            spec = per_agent("--mavlink")(spec)
        except argparse.ArgumentTypeError as exc:
            raise ValueError(f"--mavlink: {exc}") from exc
    if spec.template:
        return spec.expand(ids, "--mavlink")
    if len(ids) == 1:
        return [spec.text]
    return spec.expand(ids, "--mavlink")


def sysids(spec: PerAgent | int | None, ids: tuple[int, ...]) -> list[int | None]:
    """Per-agent --sysid filters (one integer applies to every agent); ValueError names the bad entry."""
    if spec is None:
        return [None] * len(ids)
    if isinstance(spec, int):
        if not 1 <= spec <= 255:
            raise ValueError(f"--sysid {spec}: not a MAVLink system id 1..255")
        return [spec] * len(ids)
    values = spec.expand(ids, "--sysid") if spec.template or len(spec.items) != 1 else [spec.items[0]] * len(ids)
    out: list[int | None] = []
    for v in values:
        if not v.isdigit() or not 1 <= int(v) <= 255:
            raise ValueError(f"--sysid {spec.text!r}: {v!r} is not a MAVLink system id 1..255")
        out.append(int(v))
    return out


def triples(text: str) -> tuple[tuple[float, float, float], ...]:
    """``N,E,D`` or ``N,E,D;N,E,D;...`` (one triple per agent, in the order of ``--id``)."""
    out = []
    for part in text.split(";"):
        vals = part.split(",")
        try:
            nums = tuple(float(v) for v in vals)
        except ValueError:
            nums = ()
        if len(nums) != 3 or not all(math.isfinite(v) for v in nums):
            raise argparse.ArgumentTypeError(f"{text!r}: expected N,E,D (three comma-separated numbers), "
                                             "or one such triple per agent separated by ';'")  # fmt: skip
        out.append((nums[0], nums[1], nums[2]))
    return tuple(out)


# -- argparse types that keep a single agent's parsed values as they always were (int id, str URL, int sysid,
#    one N,E,D triple), so code reading ``args.id`` etc. of a stand-alone command line is unaffected


def id_arg(text: str) -> int | tuple[int, ...]:
    """``--id``: an int for one id, a tuple of ids for a range or list."""
    ids = parse_ids(text)
    return ids[0] if len(ids) == 1 and text.strip().isdigit() else ids


def sysid_arg(text: str) -> int | PerAgent:
    """``--sysid``: an int for a plain number, else a per-agent template or list."""
    if text.strip().isdigit():
        return int(text)
    return per_agent("--sysid")(text)


def origin_arg(text: str) -> tuple[float, float, float] | tuple[tuple[float, float, float], ...]:
    """``--local-origin``: one triple, or a tuple of triples for ``N,E,D;N,E,D;...``."""
    t = triples(text)
    return t[0] if ";" not in text else t


def as_ids(value: int | tuple[int, ...]) -> tuple[int, ...]:
    return (value,) if isinstance(value, int) else tuple(value)


def as_origins(value: object, n: int) -> list[tuple[float, float, float] | None]:
    """Per-agent origins from ``origin_arg``'s value (None: from HOME_POSITION); ValueError on a count mismatch."""
    if value is None:
        return [None] * n
    assert isinstance(value, tuple)
    items = [value] if isinstance(value[0], float) else list(value)
    if len(items) != n:
        raise ValueError(f"--local-origin: {len(items)} triple(s) for {n} agents (one per id, ';'-separated)")
    return items  # type: ignore[return-value]


def altitude_arg(text: str) -> float | tuple[float, ...]:
    """``--takeoff-alt``: one positive number (m), or a comma list with one per agent."""
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if not vals or not all(math.isfinite(v) and 0.0 < v < 1e4 for v in vals):
        raise argparse.ArgumentTypeError(f"expected a positive number of metres (or one per agent, comma-separated), "
                                         f"got {text!r}")  # fmt: skip
    return vals[0] if "," not in text else vals


def as_altitudes(value: float | tuple[float, ...] | None, n: int) -> list[float | None]:
    """Per-agent take-off altitudes from ``altitude_arg``'s value (None: each agent's seeded draw)."""
    if value is None:
        return [None] * n
    if isinstance(value, float):
        return [value] * n
    if len(value) != n:
        raise ValueError(f"--takeoff-alt: {len(value)} value(s) for {n} agents (one for all, or one per id)")
    return list(value)


def host_from_args(args: argparse.Namespace) -> AgentHost:
    """The agents of a command line (``--id``, ``--mavlink``, ``--sysid``, ...), expanded per id; ValueError names the
    option. Options left out keep :class:`AgentSettings`' defaults (their one home)."""
    ids = as_ids(args.id)
    common: dict[str, Any] = {"geo_origin": args.geo_origin, "duration_s": args.duration,
                              "setpoint_kind": None if args.setpoint is None else SetpointKind(args.setpoint),
                              "accel_lead_s": args.accel_lead, "setpoint_repeat_s": args.setpoint_repeat,
                              "signing_key": None if args.signing_key is None else Path(args.signing_key)}  # fmt: skip
    common = {k: v for k, v in common.items() if v is not None}
    per_id = zip(ids, mavlink_urls(args.mavlink, ids), sysids(args.sysid, ids), as_origins(args.local_origin, len(ids)),
                 as_altitudes(args.takeoff_alt, len(ids)), strict=True)  # fmt: skip
    agents = tuple(AgentSettings(agent_id=i, mavlink_url=url, sysid=sysid, local_origin=origin, takeoff_altitude=alt,
                                 **common) for i, url, sysid, origin, alt in per_id)  # fmt: skip
    return AgentHost(mission=Path(args.mission), agents=agents, zenoh=None if args.zenoh is None else Path(args.zenoh),
                     fleet=args.fleet)  # fmt: skip
