"""``flycam-sitl campaign``: the paper's Monte Carlo experiments, batched, with figures and a report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "run missions many times from random initial positions; write summary.json, figures and report.md"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("missions", nargs="+", metavar="MISSION.toml", help="mission files (mission/*.toml)")
    parser.add_argument("--runs", type=int, default=100, help="runs per mission (default 100)")
    parser.add_argument("--seed", type=int, default=None, help="override the missions' seeds")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    parser.add_argument("--threads", type=int, default=1,
                        help="numba threads per worker for the physics kernel (default 1; --workers 1 --threads 2 "
                             "uses both cores in one process)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="Dask distributed scheduler address (e.g. tcp://10.0.0.5:8786) instead of local workers")
    parser.add_argument("--chunk-runs", type=int, default=100,
                        help="runs simulated together in one batch (default 100; bounds memory)")
    parser.add_argument("--autopilot", choices=["lee", "px4", "ardupilot"], default="lee",
                        help="lee: the law's reference straight into the Lee controller (the paper, default); px4, "
                             "ardupilot: through that autopilot's position-control envelope as the SITL flies it, "
                             "fed as an agent feeds it (docs/reproduction.md, \"On PX4 and ArduCopter\")")
    parser.add_argument("--setpoint", choices=["va", "pva"], default="va",
                        help="with --autopilot px4|ardupilot: the agents' setpoint kind (as fly --setpoint)")
    parser.add_argument("--accel-lead", type=float, default=0.2, metavar="S",
                        help="with --autopilot px4|ardupilot: the agents' acceleration lead in s (as fly "
                             "--accel-lead; default 0.2, 0 = off)")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(_parser=parser)


def run(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    if args.runs < 1:
        parser.error(f"--runs must be >= 1, got {args.runs}")
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    if args.chunk_runs < 1:
        parser.error(f"--chunk-runs must be >= 1, got {args.chunk_runs}")
    if args.seed is not None and args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    if not (0.0 <= args.accel_lead <= 2.0):
        parser.error(f"--accel-lead must be in [0, 2] s, got {args.accel_lead:g}")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out}: exists and is not a directory")

    from flycam_sitl.adapters.config.agents import SetpointKind
    from flycam_sitl.adapters.config.airframe import load_airframe
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.adapters.config.toml_fields import ConfigError
    from flycam_sitl.apps.campaign.autopilot import Autopilot, Feeding, frames_per_law_step

    feeding = Feeding(Autopilot(args.autopilot), SetpointKind(args.setpoint), args.accel_lead)
    # every mission (and its airframe) is validated before any work starts
    missions = []
    try:
        for path in args.missions:
            m = load_mission(path)
            load_airframe(m.airframe_path)
            if feeding.autopilot is not Autopilot.LEE:
                frames_per_law_step(m)
            missions.append(m)
    except (ConfigError, ValueError) as exc:
        sys.stderr.write(f"flycam-sitl campaign: error: {exc}\n")
        return 2
    names = [m.name for m in missions]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        sys.stderr.write(f"flycam-sitl campaign: error: mission name {dup[0]!r} given twice\n")
        return 2

    from flycam_sitl.apps.campaign.report import build_report
    from flycam_sitl.apps.campaign.runner import SchedulerUnreachable, run_campaign
    from flycam_sitl.apps.console import Reporter

    total = args.runs * len(missions)
    done = [0]
    bar = Reporter(sys.stderr)

    def progress(runs: int, label: str) -> None:  # one line per chunk off a terminal, a bar on one
        done[0] += runs
        bar.status("campaign", done[0], total, f"campaign: {done[0]}/{total} runs ({label})", force=True)

    try:
        meta = run_campaign(missions, args.runs, args.out, seed=args.seed, workers=args.workers,
                            scheduler=args.scheduler, chunk_runs=args.chunk_runs, threads=args.threads, feeding=feeding,
                            progress=None if args.quiet else progress)  # fmt: skip
    except SchedulerUnreachable as exc:
        bar.close()
        sys.stderr.write(f"flycam-sitl campaign: error: {exc}\n")
        return 1
    bar.close()
    summary = build_report(args.out)
    out = Reporter()
    out.grid(f"campaign: {total} runs in {meta['wall_s']:.1f} s, {meta['vehicle_steps_per_s'] / 1e6:.2f} M "
             f"vehicle-steps/s -> {args.out}",
             ["mission", "reached", "min separation", "collisions", "mean views"],
             [[c["mission"], f"{c['reached_fraction']:.2f}", f"{c['min_separation_m']:.2f} m", str(c["collisions"]),
               f"{sum(c['mean_vertices_in_view']) / c['cameras']:.2f}"] for c in summary["configs"]])  # fmt: skip
    return 0
