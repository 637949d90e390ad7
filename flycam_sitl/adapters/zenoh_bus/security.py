"""Zenoh transport security: TLS certificates and user/password authentication (docs/zenoh.md, "Security").

A :class:`ZenohSecurity` overlays a zenoh.Config (from a deployment file or the embedded defaults) with zenoh 1.x's
own keys: ``transport/link/tls/*`` and ``transport/auth/usrpwd/*``. Every field can come from a command-line option
(``--zenoh-tls-ca`` ...) or an environment variable (``FLYCAM_ZENOH_TLS_CA`` ...); the password only ever from the
environment (``FLYCAM_ZENOH_PASSWORD``) or a file (``--zenoh-password-file`` / ``FLYCAM_ZENOH_PASSWORD_FILE``), never
from an option, so that it does not show in ``ps`` or shell history.

Meaning of the TLS fields, by role:

- ``tls_ca``: the CA that signed the other side's certificate (clients: the router's; a router with ``mtls``: its
  clients'; a router linking to another router: that router's);
- ``tls_cert``/``tls_key``: this node's own certificate (a router's server certificate, whose name or IP must match the
  address clients connect to; a client's certificate when the router asks for mTLS);
- ``mtls``: a router refuses TLS clients without a certificate signed by ``tls_ca`` (a client or peer given a
  certificate always presents it: zenoh's ``enable_mtls`` on its side).

A router also takes ``users_file``: zenoh's usrpwd dictionary, one ``user:password`` per line; with it the router
refuses every client that does not give one of those users and its password.
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from flycam_sitl.adapters.zenoh_bus.session import ZenohConfigError

log = logging.getLogger(__name__)

ENV_TLS_CA = "FLYCAM_ZENOH_TLS_CA"
ENV_TLS_CERT = "FLYCAM_ZENOH_TLS_CERT"
ENV_TLS_KEY = "FLYCAM_ZENOH_TLS_KEY"
ENV_USER = "FLYCAM_ZENOH_USER"
ENV_PASSWORD = "FLYCAM_ZENOH_PASSWORD"
ENV_PASSWORD_FILE = "FLYCAM_ZENOH_PASSWORD_FILE"
_USER = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")


@dataclass(frozen=True)
class ZenohSecurity:
    """TLS and user/password settings of one zenoh node; all None/False = plain zenoh (the loopback default)."""

    tls_ca: Path | None = None
    tls_cert: Path | None = None
    tls_key: Path | None = None
    mtls: bool = False
    user: str | None = None
    password: str | None = field(default=None, repr=False)
    users_file: Path | None = None

    def __post_init__(self) -> None:
        for name, path in (("TLS CA", self.tls_ca), ("TLS certificate", self.tls_cert), ("TLS key", self.tls_key)):
            if path is not None:
                _check_pem(path, name)
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ZenohConfigError("a TLS certificate and its private key go together "
                                   "(--zenoh-tls-cert, --zenoh-tls-key)")
        if self.mtls and (self.tls_ca is None or self.tls_cert is None):
            raise ZenohConfigError("mTLS needs the clients' CA and the router's certificate and key")
        if self.user is not None and not _USER.match(self.user):
            raise ZenohConfigError(f"zenoh user {self.user!r} must be 1-64 characters of [A-Za-z0-9_.@-]")
        if self.user is not None and not self.password:
            raise ZenohConfigError(f"zenoh user {self.user!r} has no password: set {ENV_PASSWORD} or give a "
                                   f"password file (--zenoh-password-file, {ENV_PASSWORD_FILE})")  # fmt: skip
        if self.password is not None and self.user is None:
            raise ZenohConfigError("a zenoh password was given without a user (--zenoh-user, FLYCAM_ZENOH_USER)")
        if self.users_file is not None:
            read_users_file(self.users_file)

    @property
    def tls(self) -> bool:
        return self.tls_ca is not None or self.tls_cert is not None

    def apply(self, cfg: zenoh.Config) -> None:
        """Write these settings into ``cfg`` (zenoh's keys; a setting left None keeps the config's own)."""
        tls = "transport/link/tls/"
        pairs: list[tuple[str, object]] = []
        if self.tls_ca is not None:
            pairs.append((tls + "root_ca_certificate", str(self.tls_ca)))
        if self.tls_cert is not None and self.tls_key is not None:
            for side in ("listen", "connect"):
                pairs += [(f"{tls}{side}_certificate", str(self.tls_cert)),
                          (f"{tls}{side}_private_key", str(self.tls_key))]  # fmt: skip
        client_cert = self.tls_cert is not None and json.loads(cfg.get_json("mode")) != "router"
        if self.mtls or client_cert:  # zenoh sends a client certificate only with enable_mtls
            pairs.append((tls + "enable_mtls", True))
        if self.user is not None:
            pairs += [("transport/auth/usrpwd/user", self.user), ("transport/auth/usrpwd/password", self.password)]
        if self.users_file is not None:
            pairs.append(("transport/auth/usrpwd/dictionary_file", str(self.users_file)))
        for key, value in pairs:
            cfg.insert_json5(key, json.dumps(value))
        if self.tls and "tls/" not in cfg.get_json("connect/endpoints") + cfg.get_json("listen/endpoints"):
            log.warning("zenoh TLS settings given but no tls/ endpoint is configured: they have no effect")


def _check_pem(path: Path, what: str) -> None:
    try:
        head = path.read_bytes()[:4096]
    except OSError as exc:
        raise ZenohConfigError(f"{what} {path}: cannot read: {exc.strerror or exc}") from exc
    if b"-----BEGIN " not in head:
        raise ZenohConfigError(f"{what} {path}: not a PEM file (expected '-----BEGIN ...')")


def read_users_file(path: str | Path) -> list[str]:
    """The user names of a zenoh usrpwd dictionary (``user:password`` per line); ZenohConfigError names the line."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ZenohConfigError(f"users file {p}: cannot read: {exc}") from exc
    users: list[str] = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep or not _USER.match(user) or not password:
            raise ZenohConfigError(f"users file {p}, line {n}: expected 'user:password' (user of [A-Za-z0-9_.@-])")
        if user in users:
            raise ZenohConfigError(f"users file {p}, line {n}: user {user!r} given twice")
        users.append(user)
    if not users:
        raise ZenohConfigError(f"users file {p}: no 'user:password' line")
    return users


def _password(password_file: str | None, environ: Mapping[str, str]) -> str | None:
    path = password_file or environ.get(ENV_PASSWORD_FILE)
    if path:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ZenohConfigError(f"zenoh password file {path}: cannot read: {exc}") from exc
        lines = text.splitlines()
        if not lines or not lines[0].strip():
            raise ZenohConfigError(f"zenoh password file {path}: empty")
        return lines[0].strip()
    return environ.get(ENV_PASSWORD) or None


def security_from(
    tls_ca: str | None = None,
    tls_cert: str | None = None,
    tls_key: str | None = None,
    user: str | None = None,
    password_file: str | None = None,
    *,
    mtls: bool = False,
    users_file: str | None = None,
    environ: Mapping[str, str] | None = None,
) -> ZenohSecurity:
    """Settings from options, each falling back to its environment variable (``environ``, default os.environ)."""
    env = os.environ if environ is None else environ

    def path(value: str | None, var: str) -> Path | None:
        chosen = value or env.get(var)
        return Path(chosen) if chosen else None

    name = user or env.get(ENV_USER) or None
    return ZenohSecurity(
        tls_ca=path(tls_ca, ENV_TLS_CA),
        tls_cert=path(tls_cert, ENV_TLS_CERT),
        tls_key=path(tls_key, ENV_TLS_KEY),
        mtls=mtls,
        user=name,
        password=_password(password_file, env) if name else None,
        users_file=Path(users_file) if users_file else None,
    )
