"""``flycam-sitl replay DIR``: redraw trajectories.png and flight.gif from a fly run or re-fly one campaign run."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from flycam_sitl.apps import cli_types as ct

HELP = "draw trajectories.png and flight.gif of a fly run (DIR/truth.npz) or of one campaign run (re-flown)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", metavar="DIR", help="a fly output directory, or a campaign directory (with --mission, --run)")
    p.add_argument("--mission", default=None, metavar="NAME|FILE",
                   help="campaign: the mission's name (e.g. fc12_sinusoid); fly: the mission file if truth.npz "
                        "does not record it")  # fmt: skip
    p.add_argument("--run", type=ct.integer(0, 10_000_000), default=None, metavar="K", help="campaign run index")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="where to write (default: DIR for a fly run, DIR/replay/NAME_runK for a campaign)")
    p.add_argument("--fps", type=ct.number(0.5, 50.0), default=10.0, metavar="F",
                   help="animation frames per second of mission time (default 10)")
    p.add_argument("--max-frames", type=ct.integer(2, 5000), default=240, metavar="N",
                   help="at most N animation frames (longer flights are decimated)")


def run(args: argparse.Namespace) -> int:
    from flycam_sitl.apps.replay.load import ReplayError, flight_from_campaign, flight_from_fly, is_campaign
    from flycam_sitl.apps.replay.render import draw_flight

    d = Path(args.dir)
    t0 = time.perf_counter()
    try:
        if is_campaign(d):
            if args.mission is None or args.run is None:
                raise ReplayError(f"{d} is a campaign: pass --mission NAME and --run K")
            flight = flight_from_campaign(d, args.mission, args.run)
            out = Path(args.out) if args.out else d / "replay" / f"{args.mission}_run{args.run}"
        else:
            if args.run is not None:
                raise ReplayError(f"{d} is not a campaign directory (no campaign.json): --run needs one")
            flight = flight_from_fly(d, args.mission)
            out = Path(args.out) if args.out else d
    except ReplayError as exc:
        sys.stderr.write(f"flycam-sitl replay: error: {exc}\n")
        return 2
    paths = draw_flight(flight, out, fps=args.fps, max_frames=args.max_frames)
    print(f"replay {flight.label}: {len(flight.t)} samples, {flight.t[-1]:.1f} s -> "
          f"{', '.join(str(p) for p in paths)} ({time.perf_counter() - t0:.1f} s)")  # fmt: skip
    return 0
