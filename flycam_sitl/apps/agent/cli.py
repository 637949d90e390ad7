"""``flycam-sitl agent``: one formation agent (MAVLink to its autopilot, Zenoh to its neighbours and the target), or
several in one process sharing one zenoh session (``--id 0-11``, a multi-agent host: :mod:`host`)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from dataclasses import fields
from typing import TYPE_CHECKING

from flycam_sitl.adapters.config.agents import AgentHost, SetpointKind, load_agent_host
from flycam_sitl.adapters.config.toml_fields import ConfigError
from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME
from flycam_sitl.apps import cli_types as ct
from flycam_sitl.apps.agent import hostspec as hs

if TYPE_CHECKING:
    from flycam_sitl.adapters.config.mission import Mission
    from flycam_sitl.apps.agent.agent import AgentConfig

HELP = "run one formation agent: fly a PX4 or ArduCopter vehicle (MAVLink) in formation with its neighbours (Zenoh)"

#: the options an agent file (--config) replaces: name -> argparse dest
DESCRIBING = {"--id": "id", "--mavlink": "mavlink", "--mission": "mission", "--zenoh": "zenoh", "--fleet": "fleet",
              "--sysid": "sysid", "--local-origin": "local_origin", "--geo-origin": "geo_origin",
              "--takeoff-alt": "takeoff_alt", "--duration": "duration", "--setpoint": "setpoint",
              "--accel-lead": "accel_lead", "--signing-key": "signing_key",
              "--setpoint-repeat": "setpoint_repeat"}  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", default=None,
                   help="agent file describing this process's agent(s) (TOML; docs/agent-file-format.md), "
                        "instead of the options below; what fly passes its agent processes")
    p.add_argument("--id", type=hs.id_arg, default=None, metavar="I|A-B|I,J,...",
                   help="camera index in the formation (0-based); a range or comma list runs several agents in this "
                        "process on one zenoh session (a host; see docs/agent.md)")
    p.add_argument("--mavlink", default=None, metavar="URL",
                   help="autopilot connection, e.g. udpin:127.0.0.1:14540, udpout:HOST:14580, /dev/ttyACM0,921600; "
                        "for several ids a template such as udpin:127.0.0.1:{14540+p(i)} (i = the id; p(i) = the SITL "
                        "fleet's port offset, = i below 10) or a comma list")
    p.add_argument("--mission", default=None, metavar="FILE", help="mission file (mission/*.toml)")
    p.add_argument("--zenoh", metavar="CONFIG", default=None,
                   help="zenoh config file (.json5/.yaml/.toml); default: loopback peer, router tcp/127.0.0.1:7447")
    p.add_argument("--fleet", default=None, help="fleet name in the zenoh keys (default: the mission name)")
    p.add_argument("--sysid", type=hs.sysid_arg, default=None, metavar="S",
                   help="only fly the vehicle with this MAVLink system id (several ids: one for all, a template "
                        "such as {1+i%%250} (the SITL fleet's rule), or a comma list)")
    p.add_argument("--local-origin", type=hs.origin_arg, default=None, metavar="N,E,D",
                   help="mission-frame position (m) of the vehicle's LOCAL_NED origin; default: from HOME_POSITION "
                        "(several ids: one triple per agent, separated by ';')")
    p.add_argument("--geo-origin", type=ct.triple(), default=None, metavar="LAT,LON,ALT",
                   help="geodetic origin of the mission frame (used with HOME_POSITION; default: "
                        f"{','.join(map(str, DEFAULT_HOME))})")
    p.add_argument("--takeoff-alt", type=hs.altitude_arg, default=None, metavar="M",
                   help="take-off altitude (default: seeded draw within the mission's [init] altitudes; several ids: "
                        "one for all or a comma list)")
    p.add_argument("--duration", type=ct.positive(), default=None, metavar="S",
                   help="stop after S s of mission time (default: until SIGINT/SIGTERM)")
    p.add_argument("--setpoint", choices=[k.value for k in SetpointKind], default=None,
                   help="va: velocity+acceleration+yaw (latency-proof, default); pva: plus the measured position")
    p.add_argument("--accel-lead", type=ct.number(0.0, 2.0), default=None, metavar="S",
                   help="lead the acceleration setpoint by S s (a_d + S da_d/dt) to stand in for the jerk "
                        "feed-forward MAVLink cannot carry; 0 = off (default; fly uses 0.2 for the SITL)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (as the vehicle's --signing-key): sign every frame, drop "
                        "unsigned ones")
    p.add_argument("--setpoint-repeat", type=ct.number(0.0, 0.5, unit="s"), default=None, metavar="S",
                   help="resend the last setpoint when the law sent none for S s of vehicle time (a thread of its own; "
                        "docs/agent.md \"A host that never stalls its vehicles\"); 0: off (default 0.25)")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    from flycam_sitl.apps.bus_setup import add_security_arguments

    add_security_arguments(p)


def _host(args: argparse.Namespace) -> AgentHost:
    """The agent file of ``--config``, or the command line's agents; ConfigError/ValueError name the problem."""
    if args.config is None:
        missing = [opt for opt in ("--id", "--mavlink", "--mission") if getattr(args, DESCRIBING[opt]) is None]
        if missing:
            raise ValueError(f"the following arguments are required: {', '.join(missing)} (or --config FILE)")
        return hs.host_from_args(args)
    given = [opt for opt, dest in DESCRIBING.items() if getattr(args, dest) is not None]
    if given:
        raise ValueError(f"--config {args.config} describes the agents: give none of {', '.join(given)} with it")
    return load_agent_host(args.config)


def _check_keys(host: AgentHost) -> None:
    """Every signing key file readable (SigningKeyError, a ValueError, names the file)."""
    from flycam_sitl.adapters.mavlink.signing import load_key

    for key in {a.signing_key for a in host.agents if a.signing_key is not None}:
        load_key(key)


def _check_ids(host: AgentHost, cameras: int) -> None:
    for k, a in enumerate(host.agents):
        if a.agent_id >= cameras:
            reason = f"{host.mission} has cameras 0..{cameras - 1}"
            if host.path is not None:
                raise ConfigError(host.path, f"agent[{k}].id", f"{a.agent_id}: {reason}")
            raise ValueError(f"--id {a.agent_id}: {reason}")


def agent_configs(host: AgentHost, mission: Mission, fleet: str) -> list[AgentConfig]:
    """One AgentConfig per agent of ``host`` (every AgentSettings field is an AgentConfig field of the same name)."""
    from flycam_sitl.apps.agent.agent import AgentConfig

    return [AgentConfig(mission=mission, fleet=fleet, **{f.name: getattr(a, f.name) for f in fields(a)})
            for a in host.agents]  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from flycam_sitl.adapters.zenoh_bus import session
    from flycam_sitl.apps import stopping
    from flycam_sitl.apps.agent.agent import Agent
    from flycam_sitl.apps.bus_setup import configure_logging, load_bus

    configure_logging(args.log_level)
    try:
        host = _host(args)
        _check_keys(host)
    except (ConfigError, ValueError) as exc:
        sys.stderr.write(f"flycam-sitl agent: error: {exc}\n")
        return 2
    setup = load_bus(host.mission, host.fleet, host.zenoh, "agent", args)
    if setup is None:
        return 2
    try:
        _check_ids(host, setup.mission.formation.cameras)
    except (ConfigError, ValueError) as exc:
        sys.stderr.write(f"flycam-sitl agent: error: {exc}\n")
        return 2
    cfgs = agent_configs(host, setup.mission, setup.fleet)
    try:
        if len(cfgs) > 1:
            from flycam_sitl.apps.agent.host import run_host

            with session.open_session(setup.zenoh_config) as z:
                code = run_host(cfgs, z, setup.fleet)
        else:
            with session.open_session(setup.zenoh_config) as z:
                code = Agent(cfgs[0], z).run()
    except (TimeoutError, ConnectionError) as exc:
        logging.getLogger("flycam_sitl.agent").error("agent %d: %s", cfgs[0].agent_id, exc)
        code = 1
    except KeyboardInterrupt as exc:  # the first SIGINT/SIGTERM before the agents fly (apps/stopping.py)
        signum = exc.signum if isinstance(exc, stopping.Interrupted) else 2
        logging.getLogger("flycam_sitl.agent").info("agent: stopped by %s during start-up", exc)
        code = stopping.exit_code(signum)
    _exit_now(code)
    return code


def _exit_now(code: int) -> None:
    """End the agent process once its session is closed, without the interpreter's finalization: zenoh's own threads
    may still be delivering a last liveliness callback, and a thread that wants the GIL while Python finalizes is
    unwound by pthread_exit through Rust frames ("FATAL: exception not rethrown", SIGABRT; seen once in ~10 runs of an
    agent host). Only in the process's main thread (a ``flycam-sitl agent`` process, never a test calling in)."""
    as_program = os.path.basename(sys.argv[0]) in ("__main__.py", "flycam-sitl")
    if threading.current_thread() is not threading.main_thread() or not as_program:
        return
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
