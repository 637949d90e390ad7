"""Zenoh session configuration: safe embedded defaults, opt-in deployment files, opening with retries.

Embedded defaults (used when no ``--zenoh CONFIG`` is given):

- mode ``peer``, listening on ``tcp/127.0.0.1:0`` (an ephemeral loopback port), connecting to a router on
  ``tcp/127.0.0.1:7447`` if one runs (``flycam-sitl router``); peers linked through a router find each other by gossip;
- multicast scouting **off** (the zenoh default "auto" picks an external interface);
- link lease 1000 ms with 4 keep-alives per lease, so a frozen or unplugged neighbour's transport is closed, and its
  liveliness token dropped, within about 1 s (zenoh's default lease is 10 s).

A deployment file (JSON5 or YAML, read by zenoh itself; or TOML, translated to JSON) replaces these defaults section
by section, except that multicast scouting stays off unless the file mentions ``multicast`` and the lease stays
1000 ms unless the file mentions ``lease``.
"""

from __future__ import annotations

import json
import logging
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

log = logging.getLogger(__name__)

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
DEFAULT_LEASE_MS = 1000
DEFAULT_KEEP_ALIVE = 4
_MODES = ("peer", "client", "router")


class ZenohConfigError(ValueError):
    """A Zenoh configuration file or option that cannot be used (the message names file and field)."""


def build_config(
    mode: str = "peer",
    listen: Sequence[str] = ("tcp/127.0.0.1:0",),
    connect: Sequence[str] = (DEFAULT_ROUTER,),
    lease_ms: int = DEFAULT_LEASE_MS,
    multicast: bool = False,
) -> zenoh.Config:
    """A zenoh.Config from explicit settings (loopback endpoints and no multicast scouting unless asked)."""
    if mode not in _MODES:
        raise ZenohConfigError(f"zenoh mode {mode!r} is not one of {', '.join(_MODES)}")
    if not 100 <= int(lease_ms) <= 3_600_000:
        raise ZenohConfigError(f"zenoh lease {lease_ms} ms must be within 100..3600000")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    _safety(cfg, multicast=multicast, lease_ms=int(lease_ms))
    return cfg


def _safety(cfg: zenoh.Config, *, multicast: bool | None, lease_ms: int | None) -> None:
    if multicast is not None:
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast)))
    if lease_ms is not None:
        cfg.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        cfg.insert_json5("transport/link/tx/keep_alive", str(DEFAULT_KEEP_ALIVE))


def load_config_file(path: str | Path) -> zenoh.Config:
    """Read a deployment zenoh config (``.json5``/``.json``/``.yaml``/``.yml`` by zenoh, ``.toml`` by tomllib)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".toml", ".json5", ".json", ".yaml", ".yml"):
        raise ZenohConfigError(f"{p}: zenoh config must end in .json5, .json, .yaml, .yml or .toml")
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ZenohConfigError(f"{p}: cannot read zenoh config: {exc.strerror or exc}") from exc
    if suffix == ".toml":
        try:
            data: dict[str, Any] = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ZenohConfigError(f"{p}: invalid TOML: {exc}") from exc
        cfg = zenoh.Config()
        for key, value in data.items():
            try:
                cfg.insert_json5(key, json.dumps(value))
            except Exception as exc:  # zenoh raises its own ZError
                raise ZenohConfigError(f"{p}: field {key!r}: {exc}") from exc
    else:
        try:
            cfg = zenoh.Config.from_file(str(p))
        except Exception as exc:
            raise ZenohConfigError(f"{p}: invalid zenoh config: {exc}") from exc
    _safety(
        cfg,
        multicast=None if "multicast" in text else False,
        lease_ms=None if "lease" in text else DEFAULT_LEASE_MS,
    )
    return cfg


def config_for(path: str | Path | None) -> zenoh.Config:
    """The deployment file's config if ``path`` is given, else the embedded defaults."""
    return build_config() if path is None else load_config_file(path)


def open_session(cfg: zenoh.Config, timeout_s: float = 30.0) -> zenoh.Session:
    """Open a session, retrying (a client may start before its router) until ``timeout_s``; close it when done.

    A router that accepts the TCP connection but refuses the session (wrong TLS CA or server name, no client
    certificate, wrong user/password) is not retried for long: ConnectionError says so after a few attempts."""
    deadline = time.monotonic() + timeout_s
    delay = 0.1
    refused = 0
    while True:
        try:
            return zenoh.open(cfg)
        except Exception as exc:  # zenoh.ZError: router not up yet, or refusing us
            reachable = _reachable(cfg)
            refused = refused + 1 if reachable else 0
            if refused >= _REFUSALS:
                raise ConnectionError(f"zenoh router {', '.join(reachable)} accepts connections but refused the "
                                      "session: check the TLS CA and the router certificate's name, the client "
                                      "certificate (mTLS) and the user/password") from exc  # fmt: skip
            if time.monotonic() + delay > deadline:
                raise ConnectionError(f"cannot open zenoh session: {exc}") from exc
            log.info("zenoh not reachable yet (%s); retrying", str(exc).split(" at ")[0])
            time.sleep(delay)
            delay = min(1.0, delay * 2)


_REFUSALS = 3  # failed opens while the router's port answers: a refusal, not a router still starting


def _reachable(cfg: zenoh.Config) -> list[str]:
    """The tcp/tls connect endpoints of ``cfg`` whose port accepts a TCP connection (within 0.5 s each)."""
    import socket

    out: list[str] = []
    eps = json.loads(cfg.get_json("connect/endpoints") or "[]")
    for ep in [e for v in eps.values() for e in v] if isinstance(eps, dict) else eps:
        proto, _, addr = str(ep).partition("/")
        host, _, port = addr.split("#")[0].split("?")[0].rpartition(":")
        if proto not in ("tcp", "tls") or not port.isdigit():
            continue
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                out.append(str(ep))
        except OSError:
            continue
    return out


def write_client_config(path: str | Path, router_endpoint: str, lease_ms: int = DEFAULT_LEASE_MS) -> Path:
    """Write a JSON5 client config that talks only to ``router_endpoint`` (used by ``fly`` for its processes)."""
    scouting = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
    return _write_config(path, "client", [], [router_endpoint], scouting, lease_ms)


def write_router_config(path: str | Path, listen: str, lease_ms: int = DEFAULT_LEASE_MS) -> Path:
    """Write a JSON5 router config that listens on ``listen`` only and connects nowhere, without multicast scouting
    (used by ``fly`` for its router child, ``flycam-sitl router --zenoh PATH``)."""
    return _write_config(path, "router", [listen], [], {"multicast": {"enabled": False}}, lease_ms)


def _write_config(path: str | Path, mode: str, listen: list[str], connect: list[str], scouting: dict[str, Any],
                  lease_ms: int) -> Path:  # fmt: skip
    p = Path(path)
    cfg = {
        "mode": mode,
        "connect": {"endpoints": connect},
        "listen": {"endpoints": listen},
        "scouting": scouting,
        "transport": {"link": {"tx": {"lease": int(lease_ms), "keep_alive": DEFAULT_KEEP_ALIVE}}},
    }
    p.write_text("// written by flycam-sitl fly\n" + json.dumps(cfg, indent=2) + "\n", encoding="utf-8")
    return p


def free_tcp_port() -> int:
    """A currently free TCP port on 127.0.0.1 (for routers started by ``fly``, tests and benchmarks)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def router_config(listen: str, lease_ms: int = DEFAULT_LEASE_MS) -> zenoh.Config:
    """A router listening on ``listen`` only, connecting nowhere, with multicast scouting off."""
    return build_config(mode="router", listen=[listen], connect=[], lease_ms=lease_ms)


def client_config(router: str, lease_ms: int = DEFAULT_LEASE_MS) -> zenoh.Config:
    """A client of the router at ``router`` (no listening socket, no scouting)."""
    cfg = build_config(mode="client", listen=[], connect=[router], lease_ms=lease_ms)
    cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def state_publisher(z: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for periodic state samples: express (no batching delay) and DROP under congestion (a newer sample
    follows within 1/rate; blocking a control loop on a slow subscriber would be worse)."""
    return z.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP, express=True)
