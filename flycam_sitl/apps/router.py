"""``flycam-sitl router``: a zenoh router for the fleet's bus (the eclipse-zenoh wheel carries no zenohd).

Defaults: listen on tcp/127.0.0.1:7447 only, connect nowhere, multicast scouting off, 1 s lease. Containers and
multi-host deployments pass ``--listen tls/0.0.0.0:7447`` and ``--connect tls/OTHER-ROUTER:7447`` (docs/deploy.md),
or a complete zenoh config with ``--zenoh CONFIG``. Beyond loopback: TLS (``--zenoh-tls-cert/-key``, ``--zenoh-tls-ca``
and ``--zenoh-mtls``), user/password authentication (``--users FILE``) and access control generated from the mission
(``--acl-mission FILE``: each agent publishes only its own state key, the target only the target key).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import TYPE_CHECKING

from flycam_sitl.apps.bus_setup import add_security_arguments, security_from_args

if TYPE_CHECKING:
    import zenoh

    from flycam_sitl.adapters.zenoh_bus.acl import AccessControl

HELP = "run a zenoh router for the agents' bus (loopback only unless told otherwise)"
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def _endpoint(text: str) -> str:
    proto, sep, rest = text.partition("/")
    if not sep or proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws") or not rest:
        raise argparse.ArgumentTypeError(f"expected a zenoh endpoint like tcp/127.0.0.1:7447, got {text!r}")
    return text


def _host_arg(text: str) -> tuple[str, list[int]]:
    from flycam_sitl.apps.agent.hostspec import parse_ids

    user, sep, ids = text.partition("=")
    if not sep or not user:
        raise argparse.ArgumentTypeError(f"expected USER=IDS like hostB=6-11 or h=0,2, got {text!r}")
    return user, list(parse_ids(ids))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", type=_endpoint, action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN})")
    p.add_argument("--connect", type=_endpoint, action="append", default=None, metavar="ENDPOINT",
                   help="another router to link with (repeatable)")
    p.add_argument("--zenoh", metavar="CONFIG", default=None, help="complete zenoh config file instead")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_security_arguments(p, router=True)
    g = p.add_argument_group("authentication and access control")
    g.add_argument("--users", metavar="FILE", default=None,
                   help="user/password dictionary (one 'user:password' per line): refuse clients not in it")
    g.add_argument("--acl-mission", metavar="FILE", default=None,
                   help="enforce the mission's access control: user agent<i> publishes only agent i's state and "
                        "token, user target only the target's; observer users only read (docs/zenoh.md)")  # fmt: skip
    g.add_argument("--fleet", default=None, help="fleet name of the access control (default: the mission name)")
    g.add_argument("--acl-host", type=_host_arg, action="append", default=None, metavar="USER=IDS",
                   help="a multi-agent host's user and the agent ids it flies, e.g. hostB=6-11 (repeatable)")
    g.add_argument("--acl-by-cert", action="store_true",
                   help="name clients by their TLS certificate's common name (mTLS) instead of their user")
    g.add_argument("--acl-router", action="append", default=None, metavar="NAME",
                   help="a router that connects to this one, allowed all the fleet's traffic: its user (with "
                        "--acl-by-cert: its certificate's common name) (repeatable; default: router)")  # fmt: skip
    g.add_argument("--acl-router-cert", action="append", default=None, metavar="CN",
                   help="a router this one connects to (--connect tls/...), allowed all the fleet's traffic: the "
                        "common name of its TLS server certificate (repeatable)")  # fmt: skip
    g.add_argument("--print-acl", action="store_true", help="print the access_control section (JSON) and exit")


def _acl(args: argparse.Namespace) -> AccessControl | None:
    if args.acl_mission is None:
        if args.acl_host or args.print_acl:
            raise ValueError("--acl-host and --print-acl need --acl-mission FILE")
        return None
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.zenoh_bus import acl

    mission = load_mission(args.acl_mission)
    by = acl.AclIdentity.CERT_COMMON_NAME if args.acl_by_cert else acl.AclIdentity.USERNAME
    return acl.acl_for_mission(args.fleet or mission.name, mission.formation.cameras, hosts=dict(args.acl_host or []),
                               identity=by, routers=args.acl_router or ["router"],
                               router_certs=args.acl_router_cert or [])  # fmt: skip


def router_config(args: argparse.Namespace) -> tuple[zenoh.Config, AccessControl | None]:
    """The router's zenoh.Config (endpoints or ``--zenoh`` file, security, access control) and its access control;
    ConfigError/ValueError name a bad option or file."""
    from flycam_sitl.adapters.zenoh_bus import session

    if args.zenoh:
        cfg = session.load_config_file(args.zenoh)
    else:
        cfg = session.build_config(mode="router", listen=args.listen or [DEFAULT_LISTEN], connect=args.connect or [])
    security_from_args(args).apply(cfg)
    rules = _acl(args)
    if rules is not None:
        rules.apply(cfg)
        log = logging.getLogger("flycam_sitl.router")
        if not args.users and not args.acl_by_cert and not args.print_acl:
            log.warning("access control without --users names no client: every client is denied everything")
        elif args.users and not args.acl_by_cert:
            from flycam_sitl.adapters.zenoh_bus.security import read_users_file

            missing = sorted(set(rules.users()) - set(read_users_file(args.users)) - {"router", "observer"})
            if missing:
                log.info("users of the access control not in %s (they cannot connect): %s", args.users, missing)
    return cfg, rules


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        stream=sys.stderr)  # fmt: skip
    from flycam_sitl.adapters.config.toml_fields import ConfigError
    from flycam_sitl.adapters.zenoh_bus import session

    try:
        cfg, rules = router_config(args)
    except (ConfigError, ValueError, OSError) as exc:
        sys.stderr.write(f"flycam-sitl router: error: {exc}\n")
        return 2
    if args.print_acl and rules is not None:
        print(json.dumps({"access_control": rules.to_json()}, indent=2))
        return 0
    from flycam_sitl.apps import stopping

    log = logging.getLogger("flycam_sitl.router")
    try:
        with session.open_session(cfg) as z:  # a SIGINT/SIGTERM before the session is open: KeyboardInterrupt
            done = stopping.stop_event()  # from here the first SIGINT/SIGTERM closes the session
            log.info("zenoh router %s listening on %s%s%s", z.zid(), cfg.get_json("listen/endpoints"),
                     f", users of {args.users}" if args.users else "",
                     f", access control of {args.acl_mission} ({len(rules.subjects)} subjects)" if rules else "")
            print("router ready", flush=True)
            done.wait()
    except ConnectionError as exc:
        log.error("%s", exc)
        return 1
    finally:
        stopping.on_stop(None)
    return 0
