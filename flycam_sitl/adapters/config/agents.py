"""Agent files: one formation agent or a host of agents, as ``flycam-sitl agent --config FILE`` reads them.

``fly`` writes one per agent process (DIR/agents/*.toml) instead of encoding values into command lines; people may
write them too (format: docs/agent-file-format.md). Every problem raises :class:`ConfigError` naming the file and
the field (``agent[2].sysid``), as for mission files. The people's command-line forms (``--id 0-11``, templates) are
parsed by ``apps/agent/hostspec.py`` into the same :class:`AgentHost`.

Adding a per-agent option: a field of :class:`AgentSettings` (the same name as in the agent's ``AgentConfig``) and one
row of :data:`AGENT_KEYS`; the file format, its checks and the writer follow from the row.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from flycam_sitl.adapters.config.toml_fields import Table, load_versioned, resolve_relative
from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME

FORMAT_VERSION = 1
MAX_AGENTS = 256

Vec3 = tuple[float, float, float]


class SetpointKind(StrEnum):
    """What the agent streams: velocity + acceleration + yaw, or that plus the measured position."""

    VA = "va"
    PVA = "pva"


@dataclass(frozen=True)
class AgentSettings:
    """Everything one agent needs besides the loaded mission and fleet (field names are ``AgentConfig``'s)."""

    agent_id: int
    mavlink_url: str
    sysid: int | None = None  # only fly the vehicle with this MAVLink system id
    local_origin: Vec3 | None = None  # mission-frame position of the vehicle's LOCAL_NED origin (None: HOME_POSITION)
    geo_origin: Vec3 = DEFAULT_HOME  # geodetic origin of the mission frame (lat deg, lon deg, alt m)
    takeoff_altitude: float | None = None  # m; None: seeded draw within the mission's [init] altitudes
    duration_s: float | None = None  # stop after this much mission time (None: until signalled)
    setpoint_kind: SetpointKind = SetpointKind.VA
    accel_lead_s: float = 0.0  # s, acceleration lead standing in for the jerk feed-forward
    signing_key: Path | None = None  # MAVLink 2 signing key file (adapters/mavlink/signing.py); None: no signing
    #: vehicle s without a setpoint after which the setpoint repeater resends the last one (apps/agent/repeater.py);
    #: 0: no repeater
    setpoint_repeat_s: float = 0.25


@dataclass(frozen=True)
class AgentHost:
    """One agent process: its mission, bus and agents (one agent, or several sharing one zenoh session)."""

    mission: Path
    agents: tuple[AgentSettings, ...]
    zenoh: Path | None = None  # zenoh config file; None: loopback peer, router tcp/127.0.0.1:7447
    fleet: str | None = None  # fleet name in the zenoh keys; None: the mission name
    path: Path | None = None  # the agent file it was read from (None: a command line)


def _vec3(t: Table, key: str) -> Vec3:
    v = t.vector(key, 3)
    return (v[0], v[1], v[2])


def _path(t: Table, key: str) -> Path:
    raw = t.string(key)
    if not raw.strip():
        raise t.error(key, "must not be empty")
    return resolve_relative(t.path, raw)


def _url(t: Table, key: str) -> str:
    url = t.string(key)
    if not url.strip():
        raise t.error(key, "must not be empty")
    return url


@dataclass(frozen=True)
class AgentKey:
    """One per-agent key of an agent file: its AgentSettings field and how it is read and checked."""

    key: str
    field: str
    read: Callable[[Table, str], Any]


#: the per-agent keys, allowed in ``[defaults]`` (every agent) and in each ``[[agent]]`` (that agent)
AGENT_KEYS: tuple[AgentKey, ...] = (
    AgentKey("mavlink", "mavlink_url", _url),
    AgentKey("sysid", "sysid", lambda t, k: t.integer(k, ge=1, le=255)),
    AgentKey("local_origin", "local_origin", _vec3),
    AgentKey("geo_origin", "geo_origin", _vec3),
    AgentKey("takeoff_alt_m", "takeoff_altitude", lambda t, k: t.number(k, gt=0.0, lt=1e4)),
    AgentKey("duration_s", "duration_s", lambda t, k: t.number(k, gt=0.0)),
    AgentKey("setpoint", "setpoint_kind", lambda t, k: SetpointKind(t.string(k, choices=list(SetpointKind)))),
    AgentKey("accel_lead_s", "accel_lead_s", lambda t, k: t.number(k, ge=0.0, le=2.0)),
    AgentKey("signing_key", "signing_key", _path),
    AgentKey("setpoint_repeat_s", "setpoint_repeat_s", lambda t, k: t.number(k, ge=0.0, le=0.5)),
)


def _values(t: Table) -> dict[str, Any]:
    """The per-agent keys present in table ``t``, checked, by AgentSettings field."""
    return {k.field: k.read(t, k.key) for k in AGENT_KEYS if t.has(k.key)}


def _agents(root: Table, defaults: dict[str, Any]) -> tuple[AgentSettings, ...]:
    entries = root.tables("agent")
    if not entries or len(entries) > MAX_AGENTS:
        raise root.error("agent", f"give 1..{MAX_AGENTS} [[agent]] tables, got {len(entries)}")
    out: list[AgentSettings] = []
    for t in entries:
        agent_id = t.integer("id", ge=0, le=65535)
        if any(a.agent_id == agent_id for a in out):
            raise t.error("id", f"agent {agent_id} appears twice")
        values = defaults | _values(t)
        if "mavlink_url" not in values:
            raise t.error("mavlink", "missing required field (here or in [defaults])")
        t.finish()
        out.append(AgentSettings(agent_id=agent_id, **values))
    return tuple(out)


def load_agent_host(path: str | Path) -> AgentHost:
    """Load and check an agent file (paths in it are relative to the file)."""
    path = Path(path)
    root = load_versioned(path, FORMAT_VERSION)
    mission = resolve_relative(path, root.string("mission"))
    zenoh = resolve_relative(path, root.string("zenoh")) if root.has("zenoh") else None
    fleet = root.string("fleet") if root.has("fleet") else None
    d = root.table("defaults", required=False)
    defaults = _values(d)
    d.finish()
    agents = _agents(root, defaults)
    root.finish()
    return AgentHost(mission=mission, agents=agents, zenoh=zenoh, fleet=fleet, path=path)


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, Path):
        return json.dumps(str(v.resolve()))
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))  # a JSON string is a TOML basic string


def dump_agent_host(host: AgentHost, path: str | Path) -> Path:
    """Write ``host`` as an agent file that :func:`load_agent_host` reads back equal (paths written absolute)."""
    path = Path(path)
    lines = [f"format = {FORMAT_VERSION}", f"mission = {_toml_value(host.mission.resolve())}"]
    if host.zenoh is not None:
        lines.append(f"zenoh = {_toml_value(host.zenoh.resolve())}")
    if host.fleet is not None:
        lines.append(f"fleet = {_toml_value(host.fleet)}")
    for a in host.agents:
        lines += ["", "[[agent]]", f"id = {a.agent_id}"]
        values = ((k.key, getattr(a, k.field)) for k in AGENT_KEYS)
        lines += [f"{key} = {_toml_value(v)}" for key, v in values if v is not None]
    path.write_text("\n".join(lines) + "\n")
    return path

