"""``flycam-sitl fly MISSION``: the whole stack on one machine and the mission's metrics.

Starts the SITL fleet (one process, ground truth over shared memory), the target process and one agent process
per drone (each given an agent file, DIR/agents/*.toml: docs/agent-file-format.md), links them through a zenoh
router it runs as a child too (loopback TCP on a free port, multicast scouting off; restarted on the same port if it
dies: mission_run/router_child.py), prints progress while the mission runs
(naming the cameras that hold up the start, if any: mission_run/startup.py), then writes DIR/metrics.json,
DIR/distance_to_goal.png, DIR/views.png, DIR/tlogs/*.tlog (every vehicle's MAVLink traffic), DIR/logs/*.log,
DIR/truth.npz, DIR/trajectories.png and DIR/flight.gif (flycam-sitl replay redraws them). ``--view`` serves the
live view meanwhile (docs/view.md).

A part that dies mid-run (an agent, an agent host, the target) is recorded in metrics.json ("losses") and the others
fly on; ``--restart-agents`` restarts a dead agent process, which takes its vehicle back from the failsafe, and
``--restart-sitl`` a dead SITL fleet on the same ports (mission_run/sitl_restart.py). The
outputs are written (atomically) on every ending: success, a death, SIGINT/SIGTERM, a failed start (then with
"completed": false and the "reason"). Exit codes: :class:`mission_run.outputs.FlyExit` (docs/agent.md, "When a
part fails").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path

from flycam_sitl.adapters.config.world import Realism, WorldSpec
from flycam_sitl.apps import cli_types as ct

_SECONDS = ct.number(0.0, 3600.0, lo_open=True, unit="s")
_SPEED = ct.number(0.05, 20.0)
#: --autopilot choice -> the SITL's per-vehicle autopilot list (cycled over the fleet)
AUTOPILOTS = {"px4": ("px4",), "ardupilot": ("ardupilot",), "mixed": ("px4", "ardupilot")}

HELP = "run a mission end to end: SITL fleet + target + one agent per drone over Zenoh; write metrics and plots"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", metavar="MISSION", help="mission file, e.g. mission/fc6_straight.toml")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default: out/<mission name>)")
    p.add_argument("--duration", type=_SECONDS, default=None, metavar="S",
                   help="mission time to fly after the target starts (default: the mission's duration_s)")
    p.add_argument("--speed", type=_SPEED, default=1.0, metavar="K", help="simulation speed-up (default 1)")
    p.add_argument("--startup-timeout", type=_SECONDS, default=120.0, metavar="S",
                   help="seconds allowed for take-off and offboard entry of every drone: simulation "
                        "seconds over --speed (a fleet slowed by a loaded machine gets the vehicle time it needs), "
                        "and at most 10 times it of wall time; the SITL fleet's own start gets this many wall "
                        "seconds, at least 60")
    p.add_argument("--setpoint", choices=["va", "pva"], default="va",
                   help="agents' setpoint kind (see flycam-sitl agent --help)")
    p.add_argument("--accel-lead", type=ct.number(0.0, 2.0, unit="s"), default=0.2, metavar="S",
                   help="agents' acceleration lead (stand-in for jerk feed-forward; see docs/agent.md); 0 = off")
    p.add_argument("--agent-hosts", type=ct.integer(0, 1000), default=0, metavar="K",
                   help="run the agents in K multi-agent processes sharing a zenoh session each "
                        "(0 = one process per drone, default; docs/agent.md)")
    p.add_argument("--sitl-processes", type=ct.integer(0, 1000), default=0, metavar="K",
                   help="fly the SITL fleet in K worker processes (0 = sitl's default: 1 below 50 drones; "
                        "docs/mavlink.md \"Processes\")")
    p.add_argument("--view", nargs="?", type=ct.integer(1, 65535, "a port number"), const=8765, default=None,
                   metavar="PORT", help="serve the live view on http://127.0.0.1:PORT/ (default 8765; docs/view.md)")
    p.add_argument("--restart-agents", action="store_true",
                   help="restart an agent process that dies (it re-finds its vehicle in its failsafe mode and takes "
                        "it back into OFFBOARD); default: fly on without it")
    p.add_argument("--restart-sitl", action="store_true",
                   help="start the SITL fleet again on the same ports if it dies (every vehicle reboots on the "
                        "ground, the team clock goes on, the agents take off again and fly back to their slots); "
                        "default: the run ends FAILED")
    p.add_argument("--autopilot", choices=list(AUTOPILOTS), default="px4",
                   help="autopilot the SITL vehicles simulate: px4, ardupilot (ArduCopter) or mixed (alternating, "
                        "px4 first); the agents detect it (docs/ardupilot.md)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file: every vehicle link, agent and the target's clock link sign, "
                        "unsigned frames are refused and counted (docs/mavlink.md, Signing)")
    p.add_argument("--realism", type=_realism, default=Realism.NONE, metavar="none|px4|ardupilot",
                   help="the SITL's realism preset (docs/world.md): what real PX4 SIH / ArduCopter SITL showed; the "
                        "mission's [world] keys win; implies --origin home")
    p.add_argument("--origin", choices=["spawn", "home"], default=None,
                   help="the agents' local origins: given exactly (spawn, the default) or found from each vehicle's "
                        "HOME_POSITION as on a real drone (home; the default with --realism)")
    p.add_argument("--setpoint-repeat", type=ct.number(0.0, 0.5, unit="s"), default=0.25, metavar="S",
                   help="the agents' setpoint repeater: resend the last setpoint after S s without one (0: off; "
                        "docs/agent.md)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _realism(text: str) -> Realism:
    try:
        return Realism.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(name)s %(levelname)s %(message)s", stream=sys.stderr)
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.config.toml_fields import ConfigError
    from flycam_sitl.apps.mission_run.spawn import check_ground_spots

    try:
        mission = load_mission(args.mission)
        if args.realism is not Realism.NONE:  # the mission's own [world] values win over the preset
            given = {f.name for f in dataclasses.fields(WorldSpec)
                     if getattr(mission.world, f.name) != getattr(WorldSpec(), f.name)}  # fmt: skip
            mission = dataclasses.replace(mission, world=mission.world.with_realism(args.realism, given))
        check_ground_spots(mission)  # two drones standing too close on the ground: a mission error, before any start
    except (ConfigError, OSError) as exc:
        sys.stderr.write(f"flycam-sitl fly: error: {exc}\n")
        return 2  # FlyExit.USAGE
    from flycam_sitl.adapters.mavlink.signing import SigningKeyError, load_key

    try:
        key = None if args.signing_key is None else load_key(args.signing_key)
    except SigningKeyError as exc:
        sys.stderr.write(f"flycam-sitl fly: error: {exc}\n")
        return 2
    out = Path(args.out) if args.out else Path("out") / mission.name
    from flycam_sitl.apps.mission_run.outputs import FlyExit
    from flycam_sitl.apps.mission_run.runner import Runner

    runner = Runner(mission, out, duration=args.duration or mission.duration_s, speed=args.speed,
                    startup_timeout=args.startup_timeout, progress=not args.quiet, setpoint=args.setpoint,
                    accel_lead=args.accel_lead, agent_hosts=args.agent_hosts, sitl_processes=args.sitl_processes,
                    restart_agents=args.restart_agents, restart_sitl=args.restart_sitl, view_port=args.view,
                    autopilot=AUTOPILOTS[args.autopilot],
                    setpoint_repeat_s=args.setpoint_repeat,
                    origin=args.origin or ("spawn" if args.realism is Realism.NONE else "home"),
                    signing=None if key is None else (Path(args.signing_key), key))  # fmt: skip
    # SIGINT/SIGTERM (apps/stopping.py): the first raises KeyboardInterrupt, which unwinds through the runner's
    # cleanup (every process stopped, the outputs written); once the runner unwinds, signals are only noted
    try:
        metrics = runner.run()
    except OSError as exc:  # the output directory itself cannot be written
        sys.stderr.write(f"flycam-sitl fly: error: cannot write the outputs in {out}: {exc}\n")
        return int(FlyExit.FAILED)
    code = runner.exit
    if code is FlyExit.INTERRUPTED:
        sys.stderr.write(f"flycam-sitl fly: interrupted; every process stopped; outputs in {out}\n")
    elif code is FlyExit.FAILED:
        sys.stderr.write(f"flycam-sitl fly: error: {runner.reason}\n")
    else:
        print(json.dumps({k: metrics[k] for k in ("mission", "formation_reached", "min_separation_m", "exit")} |
                         {"collisions": len(metrics["collisions"]), "losses": len(metrics["losses"]),
                          "metrics": str(out / "metrics.json")}))  # fmt: skip
    return int(code)
