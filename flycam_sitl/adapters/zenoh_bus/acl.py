"""Access control of a fleet's zenoh router, generated from the mission (docs/zenoh.md, "Security").

:func:`acl_for_mission` writes zenoh 1.x's ``access_control`` section (rules, subjects, policies; default deny) so
that, through that router:

- agent ``i`` (user ``agent<i>``, or the user of the multi-agent host that flies it) may publish only
  ``flycam/<fleet>/agent/<i>/state`` and declare only the liveliness token ``@flycam/<fleet>/alive/agent/<i>``;
- the target (user ``target``) may publish only ``flycam/<fleet>/target/state`` and its token;
- the traffic bridge (user ``traffic``) may publish only traffic states, ``flycam/<fleet>/cell/*/*/*/traffic/*``
  (its own key space: no agent may publish there), and declares no token;
- every one of them, and the read-only ``observer`` users (a viewer, a logger), may subscribe to the fleet's keys and
  liveliness tokens;
- linked routers (user ``router``, or the common names of their TLS certificates) may exchange everything of the fleet;
- anything else (another fleet's keys, queries, an unknown user) is denied.

Subjects are user names of the usrpwd authentication (``AclIdentity.USERNAME``) or, with mTLS, the common names of
the clients' certificates (``AclIdentity.CERT_COMMON_NAME``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

import zenoh

from flycam_sitl.adapters.zenoh_bus import keys

#: messages a reader sends to the router (ingress) and the router delivers to it (egress)
_READ_IN = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
_READ_OUT = ("put", "delete", "liveliness_token", "reply", "declare_subscriber", "declare_liveliness_subscriber")
_ALL = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token",
        "declare_liveliness_subscriber", "liveliness_query")  # fmt: skip


class AclIdentity(Enum):
    """What names a subject: a usrpwd user or a TLS certificate's common name (mTLS)."""

    USERNAME = "usernames"
    CERT_COMMON_NAME = "cert_common_names"


class Flow(Enum):
    INGRESS = "ingress"
    EGRESS = "egress"


@dataclass(frozen=True)
class AclRule:
    id: str
    messages: tuple[str, ...]
    flows: tuple[Flow, ...]
    key_exprs: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "permission": "allow", "messages": list(self.messages),
                "flows": [f.value for f in self.flows], "key_exprs": list(self.key_exprs)}  # fmt: skip


@dataclass(frozen=True)
class AclSubject:
    id: str
    names: tuple[str, ...]
    identity: AclIdentity

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, self.identity.value: list(self.names)}


@dataclass(frozen=True)
class AclPolicy:
    rules: tuple[str, ...]
    subjects: tuple[str, ...]


@dataclass(frozen=True)
class AccessControl:
    """zenoh's ``access_control`` section (default permission deny)."""

    rules: tuple[AclRule, ...]
    subjects: tuple[AclSubject, ...]
    policies: tuple[AclPolicy, ...]

    def to_json(self) -> dict[str, Any]:
        return {"enabled": True, "default_permission": "deny",
                "rules": [r.to_json() for r in self.rules], "subjects": [s.to_json() for s in self.subjects],
                "policies": [{"rules": list(p.rules), "subjects": list(p.subjects)}
                             for p in self.policies]}  # fmt: skip

    def apply(self, cfg: zenoh.Config) -> None:
        cfg.insert_json5("access_control", json.dumps(self.to_json()))

    def users(self) -> list[str]:
        """Every name a subject lists (to check a users file against)."""
        return [n for s in self.subjects for n in s.names]


def _agent_users(cameras: int, hosts: Mapping[str, Sequence[int]] | None) -> dict[str, list[int]]:
    owner: dict[int, str] = {}
    for user, ids in (hosts or {}).items():
        for i in ids:
            if not 0 <= int(i) < cameras:
                raise ValueError(f"acl host {user!r}: agent {i} is not a camera of the mission (0..{cameras - 1})")
            if int(i) in owner:
                raise ValueError(f"acl: agent {i} given to both {owner[int(i)]!r} and {user!r}")
            owner[int(i)] = user
    out: dict[str, list[int]] = {}
    for i in range(cameras):
        out.setdefault(owner.get(i, f"agent{i}"), []).append(i)
    return out


def acl_for_mission(
    fleet: str,
    cameras: int,
    *,
    hosts: Mapping[str, Sequence[int]] | None = None,
    identity: AclIdentity = AclIdentity.USERNAME,
    observers: Sequence[str] = ("observer",),
    routers: Sequence[str] = ("router",),
    router_certs: Sequence[str] = (),
) -> AccessControl:
    """The access control of fleet ``fleet`` with ``cameras`` agents (ids 0..cameras-1).

    ``hosts`` maps a multi-agent host's user to the ids it flies (the others are ``agent<i>``); ``observers`` may
    only read; linked routers, allowed everything of the fleet, are the users ``routers`` (a router that connects to
    this one authenticates with a user) and the TLS common names ``router_certs`` (a router this one connects to
    presents its server certificate, but no user)."""
    if not 1 <= int(cameras) <= 100_000:
        raise ValueError(f"acl: {cameras} cameras, expected 1..100000")
    data, alive = f"flycam/{keys.check_fleet(fleet)}/**", f"@flycam/{fleet}/alive/**"
    rules = [AclRule("read", _READ_IN, (Flow.INGRESS,), (data, alive)),
             AclRule("deliver", _READ_OUT, (Flow.EGRESS,), (data, alive)),
             AclRule("route", _ALL, (Flow.INGRESS, Flow.EGRESS), (data, f"@flycam/{fleet}/**"))]  # fmt: skip
    subjects: list[AclSubject] = []
    policies: list[AclPolicy] = []

    def own(user: str, states: list[str], tokens: list[str], who: AclIdentity) -> None:
        rules.append(AclRule(f"publish {user}", ("put", "delete"), (Flow.INGRESS,), tuple(states)))
        granted = ["read", "deliver", f"publish {user}"]
        if tokens:
            rules.append(AclRule(f"token {user}", ("liveliness_token",), (Flow.INGRESS,), tuple(tokens)))
            granted.append(f"token {user}")
        subjects.append(AclSubject(f"user {user}", (user,), who))
        policies.append(AclPolicy(tuple(granted), (f"user {user}",)))

    for user, ids in _agent_users(int(cameras), hosts).items():
        states = [keys.agent_state_any_cell(fleet, i) for i in ids]  # its own keys, in whichever cell it flies
        own(user, states, [keys.agent_alive_any_cell(fleet, i) for i in ids], identity)
    own("target", [keys.target_state(fleet)], [keys.target_alive(fleet)], identity)
    own("traffic", [keys.traffic_state_all(fleet)], [], identity)
    if observers:
        subjects.append(AclSubject("observers", tuple(observers), identity))
        policies.append(AclPolicy(("read", "deliver"), ("observers",)))
    linked = [AclSubject(sid, tuple(names), who) for sid, names, who in
              (("routers", routers, identity), ("router certificates", router_certs, AclIdentity.CERT_COMMON_NAME))
              if names]  # fmt: skip
    subjects += linked
    if linked:
        policies.append(AclPolicy(("route",), tuple(s.id for s in linked)))
    names = [n for s in subjects for n in s.names]
    if len(set(names)) != len(names):
        raise ValueError(f"acl: a name is given two roles: {sorted(n for n in set(names) if names.count(n) > 1)}")
    return AccessControl(tuple(rules), tuple(subjects), tuple(policies))
