"""Sensitivity sweep behind docs/reproduction.md: where our own choices (unpublished constants of ref. [16], the
reading of the sinusoid's units, the target size, the initial distribution, the airframe's yaw authority) drive a
result of the paper's Sec. IV. Each row re-runs one mission of mission/ with a few fields replaced, through the same
campaign engine, and prints one markdown table row; the last line is one JSON object with all rows, the total wall
time and vehicle-steps/s, and the calibration of benchmarks/calibration.py (numba kernel basis, measured before and
after) with those figures in calibration units.

    python benchmarks/sensitivity.py [--runs 50] [--workers 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from calibration import Basis, Calibration, normalised

from flycam_sitl.apps.console import Reporter

ROOT = Path(__file__).resolve().parent.parent

# (question, mission, law overrides, target overrides, init overrides, airframe overrides)
ROWS: list[tuple[str, str, dict[str, float], dict[str, Any], dict[str, float], dict[str, float]]] = [
    ("baseline", "fc6_straight", {}, {}, {}, {}),
    ("baseline", "fc12_straight", {}, {}, {}, {}),
    ("approach speed v_max 2 m/s", "fc6_straight", {"v_max": 2.0}, {}, {}, {}),
    ("approach speed v_max 2 m/s", "fc12_straight", {"v_max": 2.0}, {}, {}, {}),
    ("approach speed v_max 4 m/s", "fc6_straight", {"v_max": 4.0}, {}, {}, {}),
    ("approach speed v_max 4 m/s", "fc12_straight", {"v_max": 4.0}, {}, {}, {}),
    ("eq. 2 K_g x 3", "fc12_straight", {"k_g": 162.75}, {}, {}, {}),
    ("weak repulsion K_d, D_d / 4", "fc12_straight", {"k_d": 500.0, "d_d": 2000.0}, {}, {}, {}),
    ("init box +-6 m", "fc6_straight", {}, {}, {"half_width_m": 6.0}, {}),
    ("init box +-6 m", "fc12_straight", {}, {}, {"half_width_m": 6.0}, {}),
    ("init box +-14 m", "fc6_straight", {}, {}, {"half_width_m": 14.0}, {}),
    ("init box +-14 m", "fc12_straight", {}, {}, {"half_width_m": 14.0}, {}),
    ("baseline", "fc8_sinusoid", {}, {}, {}, {}),
    ("weave 1.0 m/s", "fc8_sinusoid", {}, {"weave_speed": 1.0}, {}, {}),
    ("weave 0.5 m/s", "fc8_sinusoid", {}, {"weave_speed": 0.5}, {}, {}),
    ("weave 0.08 m/s (0.08 read as m/s)", "fc8_sinusoid", {}, {"weave_speed": 0.08}, {}, {}),
    ("yaw authority c_tau 0.016 m, yaw rate 2 rad/s", "fc8_sinusoid", {"yaw_rate_max": 2.0, "yaw_gain": 3.0}, {},
     {}, {"c_tau": 0.016}),
    ("weave 0.5 m/s + c_tau 0.016 m", "fc8_sinusoid", {"yaw_rate_max": 2.0, "yaw_gain": 3.0},
     {"weave_speed": 0.5}, {}, {"c_tau": 0.016}),
    ("closing damper D_d 2500 (was 8000)", "fc12_sinusoid", {"d_d": 2500.0}, {}, {}, {}),
    ("goal does not yield to neighbours", "fc12_sinusoid", {"yield_speed": 1e9}, {}, {}, {}),
    ("goal does not yield to neighbours", "fc10_sinusoid", {"yield_speed": 1e9}, {}, {}, {}),
    ("baseline", "fc10_sinusoid", {}, {}, {}, {}),
    ("goal does not yield to neighbours", "fc12_straight", {"yield_speed": 1e9}, {}, {}, {}),
    ("baseline", "fc12_sinusoid", {}, {}, {}, {}),
    ("no closing-speed limit", "fc10_sinusoid", {"brake_decel": 1e12, "brake_lag": 0.0, "brake_distance": 0.0}, {}, {},
     {}),
    ("no closing-speed limit", "fc12_sinusoid", {"brake_decel": 1e12, "brake_lag": 0.0, "brake_distance": 0.0}, {}, {},
     {}),
    ("no closing-speed limit", "fc12_straight", {"brake_decel": 1e12, "brake_lag": 0.0, "brake_distance": 0.0}, {}, {},
     {}),
    ("target 2 x 1 x 1 m", "fc8_straight", {}, {"size": (2.0, 1.0, 1.0)}, {}, {}),
    ("target 6 x 2.5 x 2 m", "fc8_straight", {}, {"size": (6.0, 2.5, 2.0)}, {}, {}),
    ("target 6 x 2.5 x 2 m", "fc8_sinusoid", {}, {"size": (6.0, 2.5, 2.0)}, {}, {}),
]


def _row(args: tuple[int, int]) -> dict[str, Any]:
    index, runs = args
    warnings.filterwarnings("ignore")
    from flycam_sitl.adapters.config.airframe import load_airframe
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.apps.campaign.engine import simulate

    what, name, law, tgt, ini, af_over = ROWS[index]
    m = load_mission(ROOT / "mission" / f"{name}.toml")
    m = dataclasses.replace(m, law=dataclasses.replace(m.law, **law), target=dataclasses.replace(m.target, **tgt),
                            init=dataclasses.replace(m.init, **ini))
    af = dataclasses.replace(load_airframe(m.airframe_path), **af_over)
    t0 = time.perf_counter()
    c = simulate(m, count=runs, airframe=af)
    n = m.formation.cameras
    reached_run = np.all(np.isfinite(c.settle_s), axis=1)
    form = np.max(np.nan_to_num(c.settle_s), axis=1)[reached_run]
    conv = c.converge_s[np.isfinite(c.converge_s)]
    views2 = c.views[:, c.views.shape[1] // 2:, :].mean(axis=(0, 1))
    side = [n // 4, 3 * n // 4]  # slots at +-90 deg (0-based)
    fr = [0, n // 2]  # front, rear
    return {
        "question": what, "mission": name, "runs": runs,
        "reached_fraction": float(reached_run.mean()),
        "eps_time_s": [float(np.nanmean(c.settle_s)), float(np.nanstd(c.settle_s))] if reached_run.any() else None,
        "formation_time_s": [float(form.mean()), float(form.std())] if form.size else None,
        "converge_time_s": [float(conv.mean()), float(conv.std())] if conv.size else None,
        "min_sep_m": float(c.min_sep.min()), "collision_runs": int((c.collisions > 0).sum()),
        "views_second_half": float(views2.mean()),
        "views_side_vs_front_rear": [float(views2[side].mean()), float(views2[fr].mean())],
        "wall_s": round(time.perf_counter() - t0, 2),
        "vehicle_steps": runs * n * m.steps * m.substeps,
    }


def _fmt(ms: list[float] | None) -> str:
    return "never" if ms is None else f"{ms[0]:.2f} ± {ms[1]:.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    jobs = [(i, args.runs) for i in range(len(ROWS))]
    cal = Calibration.measure()
    print(cal.line(), file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.workers) as pool, Reporter(sys.stderr) as bar:
        rows = []
        for k, row in enumerate(pool.imap(_row, jobs)):
            rows.append(row)
            bar.status("sweep", k + 1, len(jobs), f"sensitivity: {k + 1}/{len(jobs)} rows", force=True)
    wall = time.perf_counter() - t0
    cal = cal.again()
    print(cal.line(), file=sys.stderr)
    print("| change | mission | reached eps | time to eps (s) | formation time (s) | time to 0.25 m (s) "
          "| min sep (m) | collision runs | views 2nd half | side / front+rear |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['question']} | {r['mission']} | {r['reached_fraction']:.2f} | {_fmt(r['eps_time_s'])} "
              f"| {_fmt(r['formation_time_s'])} | {_fmt(r['converge_time_s'])} | {r['min_sep_m']:.2f} "
              f"| {r['collision_runs']}/{r['runs']} | {r['views_second_half']:.2f} "
              f"| {r['views_side_vs_front_rear'][0]:.2f} / {r['views_side_vs_front_rear'][1]:.2f} |")
    steps = sum(r["vehicle_steps"] for r in rows)
    norm = normalised(cal, Basis.NUMBA, rates={"vehicle_steps": steps / wall}, durations={"wall_s": wall})
    print(json.dumps({"benchmark": "sensitivity", "workers": args.workers, "wall_s": round(wall, 2),
                      "vehicle_steps": steps, "vehicle_steps_per_s": round(steps / wall), "rows": rows, **norm}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
