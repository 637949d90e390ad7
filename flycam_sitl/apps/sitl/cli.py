"""``flycam-sitl sitl``: run N simulated PX4-like quadrotors over MAVLink 2/UDP until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from enum import Enum
from typing import TYPE_CHECKING

from flycam_sitl.apps import cli_types as ct
from flycam_sitl.apps.sitl.world_cli import add_world_arguments, world_spec

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.config import FleetConfig

_PORT = ct.integer(0, 65535, "a port number")

HELP = "run a fleet of simulated PX4-like quadrotors speaking MAVLink 2 over UDP"


def _speed(text: str) -> float:
    if text.strip().lower() == "max":
        return math.inf
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0 or 'max', got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a number > 0 or 'max', got {text!r}")
    return v


def _floats(text: str) -> tuple[float, ...]:
    """The comma-separated numbers of ``text`` (() if one is not a number)."""
    try:
        return tuple(float(p) for p in text.split(","))
    except ValueError:
        return ()


def _utc_resume(text: str) -> tuple[float, float, float]:
    vals = _floats(text)
    rate = vals[2] if len(vals) == 3 else 0.0
    if len(vals) not in (2, 3) or not all(math.isfinite(v) and 1e9 <= v <= 4e9 for v in vals[:2]) or not (
            math.isfinite(rate) and 0.0 <= rate <= 1e6):  # fmt: skip
        raise argparse.ArgumentTypeError(f"expected UTC,WALL[,RATE] (two unix times in s, 1e9..4e9, and the sim s "
                                         f"per wall s the clock ran at), got {text!r}")  # fmt: skip
    return (vals[0], vals[1], rate)


def _home(text: str) -> tuple[float, float, float]:
    vals = _floats(text)
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT (degrees, degrees, m), got {text!r}")
    if not (-89 <= vals[0] <= 89 and -180 <= vals[1] <= 180 and -500 <= vals[2] <= 9000):
        raise argparse.ArgumentTypeError(f"home out of range: {text!r}")
    return (vals[0], vals[1], vals[2])


def _autopilot(text: str) -> tuple[str, ...]:
    from flycam_sitl.apps.sitl.personality import PERSONALITIES

    names = tuple(part.strip().lower() for part in text.split(","))
    bad = [n for n in names if n not in PERSONALITIES]
    if bad:
        raise argparse.ArgumentTypeError(f"expected {'|'.join(PERSONALITIES)} or a comma list of them, got {text!r}")
    return names


def _batched_or_pymavlink(enum_name: str) -> Callable[[str], Enum]:
    """Parser of a ``batched|pymavlink`` option into the enum ``enum_name`` of apps/sitl/config.py."""

    def parse(text: str) -> Enum:
        from flycam_sitl.apps.sitl import config

        try:
            return getattr(config, enum_name)(text.strip().lower())  # type: ignore[no-any-return]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected batched or pymavlink, got {text!r}") from None

    return parse


def _spawn(text: str) -> tuple[tuple[float, float], ...]:
    points = []
    for item in text.split(";"):
        parts = item.split(",")
        try:
            north, east = (float(v) for v in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected N,E;N,E;... (metres), got {item!r}") from None
        if not (math.isfinite(north) and math.isfinite(east)):
            raise argparse.ArgumentTypeError(f"expected finite numbers, got {item!r}")
        points.append((north, east))
    return tuple(points)


def _problems(cfg: FleetConfig) -> str:
    """FleetConfig problems named by the options the user typed (``sysid_base 7: ...`` -> ``--sysid-base 7: ...``)."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(cfg)}
    out = []
    for problem in cfg.validate():
        name, sep, rest = problem.partition(" ")
        field = name.rstrip(":")
        out.append(f"--{field.replace('_', '-')}{name[len(field):]} {rest}" if field in fields and sep else problem)
    return "; ".join(out)


def _truth_name(args: argparse.Namespace) -> str | None:
    """--truth-shm, or a name of this process's own when --view needs a truth block."""
    import os

    return args.truth_shm or (f"flycam_view_{os.getpid()}" if args.view is not None else None)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicles", type=ct.integer(1, 1000), default=1, help="number of vehicles (1..1000)")
    p.add_argument("--airframe", default=None, help="airframe TOML (default vehicles/x500.toml) or shipped name")
    p.add_argument("--base-port", type=_PORT, default=14540,
                   help="vehicle i's API link sends to base-port + p, p = 100 * (i // 10) + i %% 10 (= i below 10)")
    p.add_argument("--gcs-port", type=_PORT, default=14550,
                   help="block b = i // 250 sends its GCS links to gcs-port + b (0: no GCS links)")
    p.add_argument("--api-local-base", type=_PORT, default=14580, help="vehicle i's API link binds this + p")
    p.add_argument("--gcs-local-base", type=_PORT, default=18570, help="vehicle i's GCS link binds this + p")
    p.add_argument("--sysid-base", type=ct.integer(1, 255, "a MAVLink system id"), default=1,
                   help="vehicle i's MAVLink system id is sysid-base + i %% 250 (default 1)")
    p.add_argument("--speed", type=_speed, default=1.0, help="sim seconds per wall second, or 'max'")
    p.add_argument("--home", type=_home, default=None, help="LAT,LON,ALT of the fleet origin")
    p.add_argument("--bind", default="127.0.0.1", help="local address of every socket (default 127.0.0.1)")
    p.add_argument("--tlog", default=None, metavar="DIR", help="write DIR/vehicle_NNN.tlog per vehicle")
    p.add_argument("--tlog-append", action="store_true",
                   help="add to the tlogs already in DIR instead of starting them anew (a restarted fleet)")
    p.add_argument("--flight-log", type=ct.number(0.0, 1440.0, unit="minutes"), default=60.0, metavar="MINUTES",
                   help="minutes of flight log each vehicle keeps in memory for log download (default 60, at most "
                        "128 MiB for the fleet; 0: none). With --tlog the tlog is the log")
    p.add_argument("--seed", type=int, default=0, help="seed of the spawn jitter, wind, estimate noise and link faults")
    p.add_argument("--signing-key", default=None, metavar="FILE", help="MAVLink 2 signing key file")
    p.add_argument("--physics-rate", type=ct.positive(), default=500.0, help="physics steps per sim second")
    p.add_argument("--frame-steps", type=int, default=5, help="physics steps per protocol frame")
    p.add_argument("--spacing", type=ct.positive(), default=3.0, help="m between spawn points (a row to the east)")
    p.add_argument("--spawn", type=_spawn, default=None, metavar="N,E;N,E;...",
                   help="ground position (north, east m from home) of every vehicle, instead of the row")
    p.add_argument("--autopilot", type=_autopilot, default=("px4",), metavar="px4|ardupilot[,...]",
                   help="autopilot each vehicle simulates; a comma list cycles over the fleet (default px4)")
    p.add_argument("--truth-shm", default=None, metavar="NAME", help="publish ground truth in shared memory NAME")
    p.add_argument("--view", nargs="?", type=_PORT, const=8765, default=None, metavar="PORT",
                   help="also serve the live view on http://127.0.0.1:PORT/ (default 8765; docs/view.md)")
    p.add_argument("--battery", type=ct.number(0.0, 100.0, unit="%"), default=100.0, metavar="PCT",
                   help="charge of every battery at start (%%; per vehicle: SIM_BAT_START)")
    p.add_argument("--battery-drain", type=ct.number(0.0, 86400.0, unit="s"), default=0.0, metavar="S",
                   help="a hover empties a full battery in S s of sim time (0: the physical rate; SIM_BAT_DRAIN)")
    p.add_argument("--telemetry-encoder", type=_batched_or_pymavlink("TelemetryEncoder"), default="batched",
                   metavar="batched|pymavlink",
                   help="pack the periodic streams in one batched call per stream (default) or per message")
    p.add_argument("--inbound", type=_batched_or_pymavlink("InboundPath"), default="batched",
                   metavar="batched|pymavlink", help="decode and apply the setpoints, attitude targets and heartbeats "
                   "of one poll at once (default) or each message on its own through pymavlink")
    p.add_argument("--processes", type=ct.integer(1, 1000, "a number of processes"), default=None, metavar="K",
                   help="fly the fleet in K worker processes (default: 1 below 50 vehicles, else min(cores, N // 25))")
    p.add_argument("--utc-start", type=ct.number(1e9, 4e9, unit="s"), default=None, metavar="UNIX_S",
                   help="unix time (UTC) of sim t = 0 in SYSTEM_TIME and GPS time (default: the start's wall clock)")
    p.add_argument("--utc-resume", type=_utc_resume, default=None, metavar="UTC,WALL[,RATE]",
                   help="join a running team's clock: it read UTC (unix s) at unix wall time WALL, running RATE sim s "
                        "per wall s (default --speed); sim t = 0 gets UTC + RATE x the wall time since (a restarted "
                        "fleet; not with --utc-start)")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    add_world_arguments(p)
    p.set_defaults(_parser=p)


def _fleet_config(args: argparse.Namespace, key: bytes | None) -> FleetConfig:
    from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME
    from flycam_sitl.apps.sitl.config import FleetConfig

    return FleetConfig(
        vehicles=args.vehicles, airframe=args.airframe, base_port=args.base_port, gcs_port=args.gcs_port,
        api_local_base=args.api_local_base, gcs_local_base=args.gcs_local_base, sysid_base=args.sysid_base,
        speed=args.speed, home=args.home or DEFAULT_HOME, bind=args.bind, tlog_dir=args.tlog, signing_key=key,
        tlog_append=args.tlog_append,
        flight_log_min=args.flight_log,
        seed=args.seed, physics_rate=args.physics_rate, frame_steps=args.frame_steps, spacing=args.spacing,
        truth_shm=_truth_name(args), spawn=args.spawn, autopilot=args.autopilot, world=world_spec(args),
        battery_start=args.battery, battery_drain=args.battery_drain, telemetry_encoder=args.telemetry_encoder,
        processes=args.processes or 0, inbound=args.inbound, utc_start=args.utc_start,
        utc_resume=args.utc_resume,
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    import gc
    import logging
    import sys
    import time
    from pathlib import Path

    from flycam_sitl.adapters.config.toml_fields import ConfigError
    from flycam_sitl.adapters.mavlink.signing import SigningKeyError, load_key
    from flycam_sitl.apps import stopping
    from flycam_sitl.apps.sitl.fleet import Fleet, load_airframe
    from flycam_sitl.apps.view.launch import FleetExtras

    parser: argparse.ArgumentParser | None = getattr(args, "_parser", None)

    def fail(message: str, code: int = 2) -> int:
        if code == 2 and parser is not None:
            parser.error(message)
        sys.stderr.write(f"flycam-sitl sitl: error: {message}\n")
        return code

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(message)s",
                        stream=sys.stderr)  # fmt: skip
    key = None
    if args.signing_key:
        try:
            key = load_key(args.signing_key)
        except SigningKeyError as exc:
            return fail(str(exc))
    if args.tlog is not None and Path(args.tlog).exists() and not Path(args.tlog).is_dir():
        return fail(f"--tlog {args.tlog}: not a directory")
    cfg = _fleet_config(args, key)
    problems = _problems(cfg)
    if problems:
        return fail(problems)
    try:
        airframe = load_airframe(cfg.airframe_path())
    except ConfigError as exc:
        return fail(str(exc))
    from flycam_sitl.apps.sitl import multi

    if args.processes is not None and args.processes > cfg.vehicles:
        return fail(f"--processes {args.processes}: more than the {cfg.vehicles} vehicles")
    k = args.processes or multi.default_processes(cfg.vehicles)
    if k > 1:
        return multi.run(cfg, airframe.name, k, args.view, args.log_level)
    try:
        fleet = Fleet(cfg, airframe)
    except OSError as exc:
        return fail(str(exc.strerror or exc), 1)
    except ValueError as exc:
        return fail(str(exc))

    extras: FleetExtras | None = None
    try:
        extras = FleetExtras(fleet, args.view)  # status block beside the truth; the live view with --view
        stopping.on_stop(lambda _signum: fleet._stop.set())  # from here a signal ends fleet.run() (or never starts it)
        for line in fleet.describe():
            print(line)
        print(multi.ready_line(cfg, airframe.name), flush=True)
        # the loop allocates many short-lived, acyclic objects (messages): fewer gen-0 collections save ~7 % CPU
        gc.collect()
        gc.freeze()
        gc.set_threshold(100_000, 50, 100)
        w0 = time.monotonic()
        if cfg.utc_resume is not None:  # the clock starts now
            fleet.unix_start = cfg.unix_start_at(time.time())
            if fleet.flight_log is not None:
                fleet.flight_log.unix_start = fleet.unix_start
        stopping.say(multi.clock_line(fleet.unix_start))  # a parent that died: no broken pipe
        fleet.run()
        wall = time.monotonic() - w0
        stopping.say(multi.stopped_line(fleet.t, wall, fleet.overruns))  # a parent that died: no broken pipe
    finally:
        stopping.on_stop(None)
        if extras is not None:
            extras.close()
        fleet.close()
    return 0
