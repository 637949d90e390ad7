"""``flycam-sitl view``: serve the live fleet view on 127.0.0.1 (docs/view.md)."""

from __future__ import annotations

import argparse

from flycam_sitl.apps import cli_types as ct

HELP = "serve a live view of a running fleet (top view, vehicle table, formation error) on 127.0.0.1"
DEFAULT_PORT = 8765


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--truth-shm", required=True, metavar="NAME",
                   help="the fleet's ground-truth shared memory (flycam-sitl sitl --truth-shm NAME)")  # fmt: skip
    p.add_argument("--port", type=ct.integer(0, 65535, "a port number"), default=DEFAULT_PORT,
                   help=f"HTTP port on 127.0.0.1 (default {DEFAULT_PORT}; 0: any free port)")  # fmt: skip
    p.add_argument("--rate", type=ct.number(0.5, 50.0), default=10.0, metavar="HZ", help="updates per second")
    p.add_argument("--zenoh", default=None, metavar="CONFIG", help="zenoh config file: show the target and agents")
    p.add_argument("--fleet", default=None, metavar="NAME", help="zenoh fleet name (default: the mission's name)")
    p.add_argument("--mission", default=None, metavar="FILE", help="mission file: formation slots and errors")
    from flycam_sitl.apps.bus_setup import add_security_arguments

    add_security_arguments(p)


def run(args: argparse.Namespace) -> int:
    import logging
    import sys

    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.config.toml_fields import ConfigError
    from flycam_sitl.apps.view.bus import build_frame, open_bus
    from flycam_sitl.apps.view.server import ViewServer
    from flycam_sitl.apps.view.source import FleetSource

    logging.basicConfig(level=logging.WARNING, format="%(name)s %(levelname)s %(message)s", stream=sys.stderr)
    offsets, fleet_name = None, args.fleet
    if args.mission:
        try:
            mission = load_mission(args.mission)
        except (ConfigError, OSError) as exc:
            sys.stderr.write(f"flycam-sitl view: error: {exc}\n")
            return 2
        offsets = mission.formation.offsets()
        fleet_name = fleet_name or mission.name
    if args.zenoh and not fleet_name:
        sys.stderr.write("flycam-sitl view: error: --zenoh needs --fleet NAME or --mission FILE\n")
        return 2
    from flycam_sitl.apps import stopping

    stop = stopping.stop_event()  # the first SIGINT/SIGTERM stops the server; earlier: KeyboardInterrupt (main)
    source = FleetSource(args.truth_shm)
    seq = [0]
    try:
        with open_bus(args.zenoh, fleet_name, offsets, args) as bus:

            def make_frame() -> bytes:
                seq[0] += 1
                snap = source.poll()
                return build_frame(seq[0], source.state, source.session, snap, bus).to_json()

            try:
                server = ViewServer(make_frame, args.port, args.rate).start()
            except OSError as exc:
                sys.stderr.write(f"flycam-sitl view: error: cannot listen on 127.0.0.1:{args.port}: {exc}\n")
                return 1
            print(f"view: {server.url} (fleet truth {args.truth_shm!r}, {args.rate:g} Hz)", flush=True)
            stop.wait()
            server.stop()
    except (ConnectionError, ValueError) as exc:  # ValueError: a bad zenoh file or security option
        sys.stderr.write(f"flycam-sitl view: error: {exc}\n")
        return 1
    finally:
        stopping.on_stop(None)
        source.close()
    return 0
