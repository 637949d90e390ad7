"""``flycam-sitl traffic``: the stand-alone traffic bridge of a deployment (docs/deploy.md, docs/zenoh.md "Traffic").

It listens where the vehicles' GCS links send (``--gcs udpin:HOST:PORT``, one per MAVLink network of 250 vehicles,
in block order) as a ground station does, and publishes on the bus every vehicle whose agent holds no liveliness
token, marked as traffic, from the vehicle's own estimate (GLOBAL_POSITION_INT). ``fly`` runs the same bridge in its
own process on its GCS links.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from flycam_sitl.apps import cli_types as ct
from flycam_sitl.apps.bus_setup import add_security_arguments, configure_logging, load_bus_setup

HELP = "publish on the bus, as traffic, every vehicle whose agent is gone (from the GCS links)"
log = logging.getLogger("flycam_sitl.traffic")


def _gcs(text: str) -> tuple[str, int]:
    kind, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpin", "udp") or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected udpin:HOST:PORT (where the GCS links send), got {text!r}")
    return host, int(port)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", required=True, metavar="FILE", help="mission file (cameras, rho, the fleet name)")
    p.add_argument("--gcs", type=_gcs, action="append", default=None, metavar="udpin:HOST:PORT",
                   help="where the vehicles' GCS links send, one per block of 250 vehicles in block order "
                        "(repeatable; default udpin:127.0.0.1:14550)")  # fmt: skip
    p.add_argument(
        "--sysid-base",
        type=ct.integer(1, 255),
        default=1,
        help="sysid of vehicle 0 of each block (camera i = block * 250 + sysid - base; default 1)",
    )
    p.add_argument(
        "--geo-origin",
        type=ct.triple(),
        default=None,
        metavar="LAT,LON,ALT",
        help="geodetic origin of the mission frame (default: PX4 SITL's home, the fleet's default)",
    )
    p.add_argument(
        "--rate",
        type=ct.number(1.0, 50.0),
        default=None,
        metavar="HZ",
        help="GLOBAL_POSITION_INT rate asked of a vehicle without its agent (1..50, default 10)",
    )
    p.add_argument("--zenoh", metavar="CONFIG", default=None, help="zenoh config file (default: loopback peer)")
    p.add_argument("--fleet", default=None, help="fleet name in the zenoh keys (default: the mission name)")
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing key of the vehicles (sign what we send, accept their signed frames)",
    )
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_security_arguments(p)


def run(args: argparse.Namespace) -> int:
    configure_logging(args.log_level)
    setup = load_bus_setup(args, "traffic")
    if setup is None:
        return 2
    from flycam_sitl.adapters.mavlink.client.gcs_links import GcsLinks
    from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME
    from flycam_sitl.adapters.mavlink.signing import SigningKeyError, load_key
    from flycam_sitl.adapters.zenoh_bus import session
    from flycam_sitl.apps.traffic.bridge import TRAFFIC_HZ, TrafficBridge

    try:
        key = None if args.signing_key is None else load_key(args.signing_key)
    except SigningKeyError as exc:
        sys.stderr.write(f"flycam-sitl traffic: error: {exc}\n")
        return 2
    gcs = args.gcs or [("127.0.0.1", 14550)]
    hosts = {h for h, _ in gcs}
    if len(hosts) > 1:
        sys.stderr.write(f"flycam-sitl traffic: error: --gcs: one host for every port, got {sorted(hosts)}\n")
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    m = setup.mission
    try:
        with GcsLinks([p for _, p in gcs], args.geo_origin or DEFAULT_HOME, host=gcs[0][0], signing_key=key) as links:
            with session.open_session(setup.zenoh_config) as z:
                bridge = TrafficBridge(z, setup.fleet, m.formation.cameras, links, m.law.rho, args.sysid_base,
                                       args.rate or TRAFFIC_HZ)  # fmt: skip
                log.info("traffic: fleet %s, %d cameras, GCS links on %s", setup.fleet, m.formation.cameras,
                         ", ".join(f"{h}:{p}" for h, p in gcs))  # fmt: skip
                try:
                    bridge.run(stop)
                except KeyboardInterrupt:
                    pass
                log.info("traffic: stopped; published %s", bridge.stats.as_dict())
    except OSError as exc:
        sys.stderr.write(f"flycam-sitl traffic: error: cannot listen on {gcs}: {exc}\n")
        return 1
    except (TimeoutError, ConnectionError) as exc:
        log.error("traffic: %s", exc)
        return 1
    return 0
