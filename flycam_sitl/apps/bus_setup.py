"""What every Zenoh-speaking sub-command reads first: its mission, its fleet name and its zenoh configuration."""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flycam_sitl.adapters.config.mission import Mission

if TYPE_CHECKING:
    from flycam_sitl.adapters.zenoh_bus.security import ZenohSecurity


@dataclass(frozen=True)
class BusSetup:
    mission: Mission
    fleet: str
    zenoh_config: Any  # zenoh.Config


def configure_logging(level: str) -> None:
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)


class _NoPassword(argparse.Action):
    def __call__(self, parser: argparse.ArgumentParser, *_: Any, **__: Any) -> None:
        parser.error("no password on the command line (it shows in ps and shell history): "
                     "set FLYCAM_ZENOH_PASSWORD or give --zenoh-password-file FILE")  # fmt: skip


def add_security_arguments(p: argparse.ArgumentParser, router: bool = False) -> None:
    """The zenoh TLS and user options of every command that opens a session (docs/zenoh.md, "Security"); each falls
    back to its FLYCAM_ZENOH_* environment variable. There is no password option: FLYCAM_ZENOH_PASSWORD or a file."""
    g = p.add_argument_group("zenoh security (each defaults to its FLYCAM_ZENOH_* environment variable)")
    g.add_argument("--zenoh-tls-ca", metavar="PEM", default=None,
                   help="CA certificate that signed the router's certificate (FLYCAM_ZENOH_TLS_CA)"
                   + ("; with --zenoh-mtls also the clients'" if router else ""))  # fmt: skip
    g.add_argument("--zenoh-tls-cert", metavar="PEM", default=None,
                   help=("the router's certificate" if router else "this client's certificate, if the router asks "
                         "for mTLS") + " (FLYCAM_ZENOH_TLS_CERT)")  # fmt: skip
    g.add_argument("--zenoh-tls-key", metavar="PEM", default=None,
                   help="private key of --zenoh-tls-cert (FLYCAM_ZENOH_TLS_KEY)")
    g.add_argument("--zenoh-user", metavar="NAME", default=None,
                   help="user name for the router's user/password authentication (FLYCAM_ZENOH_USER); the password "
                        "comes from FLYCAM_ZENOH_PASSWORD or --zenoh-password-file")  # fmt: skip
    g.add_argument("--zenoh-password-file", metavar="FILE", default=None,
                   help="file whose first line is the password (FLYCAM_ZENOH_PASSWORD_FILE)")
    g.add_argument("--zenoh-password", action=_NoPassword, help=argparse.SUPPRESS)  # not a prefix of the above
    if router:
        g.add_argument("--zenoh-mtls", action="store_true",
                       help="require a client certificate signed by --zenoh-tls-ca (mutual TLS)")


def security_from_args(args: argparse.Namespace) -> ZenohSecurity:
    """The options of :func:`add_security_arguments` (absent ones from the environment); ZenohConfigError if bad."""
    from flycam_sitl.adapters.zenoh_bus.security import security_from

    return security_from(getattr(args, "zenoh_tls_ca", None), getattr(args, "zenoh_tls_cert", None),
                         getattr(args, "zenoh_tls_key", None), getattr(args, "zenoh_user", None),
                         getattr(args, "zenoh_password_file", None), mtls=getattr(args, "zenoh_mtls", False),
                         users_file=getattr(args, "users", None))  # fmt: skip


def load_bus_setup(args: argparse.Namespace, command: str) -> BusSetup | None:
    """``--mission``, ``--fleet``, ``--zenoh`` and the security options checked; on a bad value one error line on
    stderr and None."""
    return load_bus(args.mission, args.fleet, args.zenoh, command, args)


def load_bus(mission_path: str | Path, fleet: str | None, zenoh: str | Path | None, command: str,
             args: argparse.Namespace | None = None) -> BusSetup | None:  # fmt: skip
    """The mission file, fleet name (default: the mission name) and zenoh config (with the security options of
    ``args``, or of the environment) checked; on a bad value one error line on stderr (``flycam-sitl COMMAND:
    error: ...``) and None."""
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.config.toml_fields import ConfigError
    from flycam_sitl.adapters.zenoh_bus import keys

    try:
        mission = load_mission(mission_path)
        fleet_name = keys.check_fleet(fleet or mission.name)
        zcfg = zenoh_config(zenoh, args)
    except (ConfigError, ValueError, OSError) as exc:
        sys.stderr.write(f"flycam-sitl {command}: error: {exc}\n")
        return None
    return BusSetup(mission, fleet_name, zcfg)


def zenoh_config(path: str | Path | None, args: argparse.Namespace | None = None) -> Any:
    """The zenoh.Config of ``--zenoh PATH`` (or the embedded defaults) with the security options of ``args`` (or of
    the FLYCAM_ZENOH_* environment) applied; ZenohConfigError (a ValueError) names a bad file or option."""
    from flycam_sitl.adapters.zenoh_bus import session

    cfg = session.config_for(path)
    security_from_args(args or argparse.Namespace()).apply(cfg)
    return cfg
