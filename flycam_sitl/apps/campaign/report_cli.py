"""``flycam-sitl report DIR``: redraw a campaign's figures, summary.json and report.md from its npz files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "redraw a campaign directory's figures, summary.json and report.md from its per-run arrays"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", type=Path, metavar="DIR", help="output directory of `flycam-sitl campaign`")
    parser.add_argument("--power", action="store_true",
                        help="also estimate, from the observed variance, the runs per configuration each claim needs")
    parser.add_argument("--compare", nargs="+", type=Path, default=None, metavar="OTHER",
                        help="other campaign directories of the same missions (e.g. --autopilot px4, ardupilot) to "
                             "show beside DIR: figures 3-6 and the claims with a column per campaign")
    parser.set_defaults(_parser=parser)


def run(args: argparse.Namespace) -> int:
    if not args.directory.is_dir():
        args._parser.error(f"{args.directory}: not a directory")
    for other in args.compare or []:
        if not other.is_dir():
            args._parser.error(f"--compare {other}: not a directory")
    from flycam_sitl.apps.campaign.report import build_report

    try:
        summary = build_report(args.directory, power=args.power, compare=args.compare)
    except (FileNotFoundError, KeyError, ValueError) as exc:
        sys.stderr.write(f"flycam-sitl report: error: {exc}\n")
        return 2
    for c in summary["claims"]:
        p = "" if c["p_value"] is None else f", p = {c['p_value']:.2g}"
        print(f"{c['verdict']:>16}: {c['claim']} ({c['config']}{p})")
    for r in summary.get("power", []):
        need = "never" if r["runs_needed"] is None else r["runs_needed"]
        print(f"{'runs needed':>16}: {need} for {r['key']} ({r['config']}; have {r['runs']})")
    print(f"{len(summary['configs'])} missions -> {args.directory / 'report.md'}")
    return 0
