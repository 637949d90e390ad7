"""Campaign benchmark: the whole paper campaign of Sec. IV through `flycam_sitl.apps.campaign`.

FC-6, 8, 10, 12 x straight and sinusoid x 100 runs (7 200 simulated cameras), each run 20 s of flight with the
physics at the missions' rate (500 Hz: 10 000 RK4 steps of the Lee-controlled quadrotor per camera) and the formation
law at 1/dk = 25 Hz. Neither rate nor duration is shortened. Prints one line per mission and, on the last line, one
JSON object with the wall time and vehicle-steps/s, and the calibration of benchmarks/calibration.py (numba kernel
basis) measured before and after with the same figures in calibration units. Bar: <= 60 s on the 2-core dev
machine, goal 20 s. ``--autopilots lee,px4`` runs the campaign once per autopilot (``flycam-sitl campaign
--autopilot``), one after the other in this process, and adds each one's wall time and its ratio to the first's
(issue 27's bar: px4 within 3x of lee on 2 cores).

    python benchmarks/campaign.py [--workers 2] [--threads 1] [--runs 100] [--out DIR] [--autopilots lee,px4]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from calibration import Basis, Calibration, normalised

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = [f"fc{n}_{t}.toml" for t in ("straight", "sinusoid") for n in (6, 8, 10, 12)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--threads", type=int, default=1, help="numba threads per worker (try --workers 1 --threads 2)")
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None, help="keep the campaign directory here")
    ap.add_argument("--autopilots", default="lee", help="comma-separated: lee, px4, ardupilot (default lee)")
    args = ap.parse_args()
    autopilots = args.autopilots.split(",")

    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.apps.campaign.engine import simulate
    from flycam_sitl.apps.campaign.report import build_report
    from flycam_sitl.apps.campaign.runner import run_campaign
    from flycam_sitl.apps.console import Reporter

    cal = Calibration.measure()
    print(cal.line(), file=sys.stderr, flush=True)
    missions = [load_mission(ROOT / "mission" / m) for m in MISSIONS]
    simulate(missions[0], count=1)  # JIT / cache warm-up in this process (workers load the on-disk cache)
    from flycam_sitl.apps.campaign.autopilot import Autopilot, Feeding

    walls: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        total, done = args.runs * len(missions) * len(autopilots), [0]
        with Reporter(sys.stderr) as bar:

            def progress(runs: int, label: str) -> None:
                done[0] += runs
                bar.status("campaign", done[0], total, f"campaign: {done[0]}/{total} runs ({label})", force=True)

            for name in autopilots:
                feeding = Feeding(Autopilot(name))
                simulate(missions[0], count=1, feeding=feeding)  # this path's kernels compiled or loaded
                out = (args.out or Path(tmp)) / name if len(autopilots) > 1 else (args.out or Path(tmp))
                t0 = time.perf_counter()
                meta = run_campaign(missions, args.runs, out, workers=args.workers, threads=args.threads,
                                    feeding=feeding, progress=progress)  # fmt: skip
                walls[name] = wall = time.perf_counter() - t0
                print(f"{name}: wall {wall:.1f} s (load {os.getloadavg()[0]:.1f})", file=sys.stderr, flush=True)
        t1 = time.perf_counter()
        summary = build_report(out)
        report_s = time.perf_counter() - t1
    cal = cal.again()
    print(cal.line(), file=sys.stderr)
    for c in summary["configs"]:
        print(f"{c['mission']:>14}: {c['runs']} runs, reached {c['reached_fraction']:.2f}, "
              f"collision runs {c['collision_runs']}, compute {c['wall_s']:.1f} s", file=sys.stderr)
    result = {
        "benchmark": "campaign",
        "missions": len(missions),
        "runs_per_mission": args.runs,
        "cameras_total": sum(m.formation.cameras for m in missions) * args.runs,
        "duration_s": sorted({m.duration_s for m in missions}),
        "physics_rate_hz": sorted({m.physics_rate_hz for m in missions}),
        "law_rate_hz": sorted({round(1.0 / m.dk, 6) for m in missions}),
        "workers": args.workers,
        "threads": args.threads,
        "vehicle_steps": meta["vehicle_steps"],
        "wall_s": round(wall, 2),
        "report_s": round(report_s, 2),
        "vehicle_steps_per_s": round(meta["vehicle_steps"] / wall),
        "bar_s": 60.0,
        "goal_s": 20.0,
        "within_bar": wall <= 60.0,
        "autopilots": autopilots,
        "wall_s_per_autopilot": {k: round(v, 2) for k, v in walls.items()},
        "ratio_to_first": {k: round(v / walls[autopilots[0]], 2) for k, v in walls.items()},
        "loadavg_1min_end": round(os.getloadavg()[0], 2),
        **normalised(cal, Basis.NUMBA, rates={"vehicle_steps": meta["vehicle_steps"] / wall},
                     durations={"wall_s": wall, **{f"wall_s_{k}": v for k, v in walls.items()}}),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
