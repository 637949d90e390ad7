"""``flycam-sitl agent``: one formation agent (MAVLink to its autopilot, Zenoh to its neighbours and the target), or
several in one process sharing one zenoh session (``--id 0-11``, a multi-agent host: :mod:`host`)."""

from __future__ import annotations

import argparse
import logging
import sys

from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME
from flycam_sitl.apps import cli_types as ct
from flycam_sitl.apps.agent import hostspec as hs

HELP = "run one formation agent: fly a PX4-compatible vehicle (MAVLink) in formation with its neighbours (Zenoh)"

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=hs.id_arg, required=True, metavar="I|A-B|I,J,...",
                   help="camera index in the formation (0-based); a range or comma list runs several agents in this "
                        "process on one zenoh session (a host; see docs/agent.md)")
    p.add_argument("--mavlink", required=True, metavar="URL",
                   help="autopilot connection, e.g. udpin:127.0.0.1:14540, udpout:HOST:14580, /dev/ttyACM0,921600; "
                        "for several ids a template such as udpin:127.0.0.1:{14540+p(i)} (i = the id; p(i) = the SITL "
                        "fleet's port offset, = i below 10) or a comma list")
    p.add_argument("--mission", required=True, metavar="FILE", help="mission file (mission/*.toml)")
    p.add_argument("--zenoh", metavar="CONFIG", default=None,
                   help="zenoh config file (.json5/.yaml/.toml); default: loopback peer, router tcp/127.0.0.1:7447")
    p.add_argument("--fleet", default=None, help="fleet name in the zenoh keys (default: the mission name)")
    p.add_argument("--sysid", type=hs.sysid_arg, default=None, metavar="S",
                   help="only fly the vehicle with this MAVLink system id (several ids: one for all, a template "
                        "such as {1+i%250} (the SITL fleet's rule), or a comma list)")
    p.add_argument("--local-origin", type=hs.origin_arg, default=None, metavar="N,E,D",
                   help="mission-frame position (m) of the vehicle's LOCAL_NED origin; default: from HOME_POSITION "
                        "(several ids: one triple per agent, separated by ';')")
    p.add_argument("--geo-origin", type=ct.triple(), default=DEFAULT_HOME, metavar="LAT,LON,ALT",
                   help="geodetic origin of the mission frame (used with HOME_POSITION)")
    p.add_argument("--takeoff-alt", type=hs.altitude_arg, default=None, metavar="M",
                   help="take-off altitude (default: seeded draw within the mission's [init] altitudes; several ids: "
                        "one for all or a comma list)")
    p.add_argument("--duration", type=ct.positive(), default=None, metavar="S",
                   help="stop after S s of mission time (default: until SIGINT/SIGTERM)")
    p.add_argument("--setpoint", choices=["va", "pva"], default="va",
                   help="va: velocity+acceleration+yaw (latency-proof, default); pva: plus the measured position")
    p.add_argument("--accel-lead", type=ct.number(0.0, 2.0), default=0.0, metavar="S",
                   help="lead the acceleration setpoint by S s (a_d + S da_d/dt) to stand in for the jerk "
                        "feed-forward MAVLink cannot carry; 0 = off (default; fly uses 0.2 for the SITL)")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])


def run(args: argparse.Namespace) -> int:
    from flycam_sitl.adapters.zenoh_bus import session
    from flycam_sitl.apps.agent.agent import Agent, AgentConfig
    from flycam_sitl.apps.bus_setup import configure_logging, load_bus_setup

    configure_logging(args.log_level)
    setup = load_bus_setup(args, "agent")
    if setup is None:
        return 2
    mission, fleet, zcfg = setup.mission, setup.fleet, setup.zenoh_config
    ids = hs.as_ids(args.id)
    bad = [i for i in ids if i >= mission.formation.cameras]
    try:
        if bad:
            raise ValueError(f"--id {bad[0]}: {args.mission} has cameras 0..{mission.formation.cameras - 1}")
        urls = hs.mavlink_urls(args.mavlink, ids)
        sysids = hs.sysids(args.sysid, ids)
        origins = hs.as_origins(args.local_origin, len(ids))
        alts = hs.as_altitudes(args.takeoff_alt, len(ids))
    except ValueError as exc:
        sys.stderr.write(f"flycam-sitl agent: error: {exc}\n")
        return 2
    cfgs = [AgentConfig(
        agent_id=i, mavlink_url=url, mission=mission, fleet=fleet, sysid=sysid,
        local_origin=origin, geo_origin=args.geo_origin, takeoff_altitude=alt,
        duration_s=args.duration, setpoint_kind=args.setpoint, accel_lead_s=args.accel_lead,
    ) for i, url, sysid, origin, alt in zip(ids, urls, sysids, origins, alts, strict=True)]  # fmt: skip
    if len(cfgs) > 1:
        from flycam_sitl.apps.agent.host import run_host

        with session.open_session(zcfg) as z:
            return run_host(cfgs, z, fleet)
    try:
        with session.open_session(zcfg) as z:
            return Agent(cfgs[0], z).run()
    except (TimeoutError, ConnectionError) as exc:
        logging.getLogger("flycam_sitl.agent").error("agent %d: %s", ids[0], exc)
        return 1
