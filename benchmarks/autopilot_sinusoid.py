"""Why the sinusoid gets worse through PX4's and ArduCopter's envelopes, and which parameters recover it
(docs/reproduction.md, "On PX4 and ArduCopter"). Each row flies one mission through the campaign engine
(``flycam-sitl campaign --autopilot``) with the setpoint kind, acceleration lead and PARAM_SETs of the row, and
prints one markdown row:

- the slot's demand: the largest horizontal goal acceleration |a_g| over the flight, the tilt it needs
  (atan(|a_g| / g)) and the share of 10-20 s in which it needs more than the row's tilt limit;
- what the cameras did: the largest tilt, the share of 10-20 s within 0.5 deg of the tilt limit, the time to stay
  within 0.25 m (per camera, mean), the runs with every camera within 0.25 m at the end, the median goal error over
  10-20 s, the mean vertices in view over 10-20 s.

The last line is one JSON object with every row and the calibration of benchmarks/calibration.py.

    python benchmarks/autopilot_sinusoid.py [--runs 20] [--mission fc8_sinusoid]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from calibration import Calibration

ROOT = Path(__file__).resolve().parent.parent
G = 9.81

# (row, autopilot, setpoint, acceleration lead s, PARAM_SETs replacing / adding to the mission's for that autopilot)
ROWS: list[tuple[str, str, str, float, dict[str, float]]] = [
    ("the paper: Lee controller alone", "lee", "va", 0.0, {}),
    ("PX4, tilt at PX4's 45 deg (fly's defaults otherwise)", "px4", "va", 0.2, {"MPC_TILTMAX_AIR": 45.0}),
    ("PX4, 45 deg, no acceleration lead", "px4", "va", 0.0, {"MPC_TILTMAX_AIR": 45.0}),
    ("PX4, 45 deg, acceleration lead 0.4 s", "px4", "va", 0.4, {"MPC_TILTMAX_AIR": 45.0}),
    ("PX4, 45 deg, position too (pva)", "px4", "pva", 0.2, {"MPC_TILTMAX_AIR": 45.0}),
    ("PX4, MPC_TILTMAX_AIR 60 (the shipped sinusoid missions)", "px4", "va", 0.2, {"MPC_TILTMAX_AIR": 60.0}),
    ("PX4, MPC_TILTMAX_AIR 70", "px4", "va", 0.2, {"MPC_TILTMAX_AIR": 70.0}),
    ("PX4, MPC_TILTMAX_AIR 70, MPC_XY_VEL_I_ACC 10", "px4", "va", 0.2,
     {"MPC_TILTMAX_AIR": 70.0, "MPC_XY_VEL_I_ACC": 10.0}),
    ("ArduCopter, its ANGLE_MAX 3000 cdeg and PSC_VELXY_D 0.5", "ardupilot", "va", 0.2,
     {"ANGLE_MAX": 3000.0, "PSC_VELXY_D": 0.5}),
    ("ArduCopter, ANGLE_MAX 7000, PSC_VELXY_D 0.5", "ardupilot", "va", 0.2, {"ANGLE_MAX": 7000.0, "PSC_VELXY_D": 0.5}),
    ("ArduCopter, ANGLE_MAX 6000, PSC_VELXY_D 0.2 (the shipped sinusoid missions)", "ardupilot", "va", 0.2,
     {"ANGLE_MAX": 6000.0, "PSC_VELXY_D": 0.2}),
]


def _tilt_limit(autopilot: str, mission: Any, airframe: Any) -> float:
    if autopilot == "lee":
        return 90.0
    from flycam_sitl.apps.campaign.autopilot import Autopilot, envelope_overrides

    return float(envelope_overrides(Autopilot(autopilot), mission, airframe).get("MPC_TILTMAX_AIR", 45.0))


def row(name: str, autopilot: str, setpoint: str, lead: float, params: dict[str, float], mission_name: str,
        runs: int) -> dict[str, Any]:  # fmt: skip
    from flycam_sitl.adapters.config.agents import SetpointKind
    from flycam_sitl.adapters.config.airframe import load_airframe
    from flycam_sitl.adapters.config.mission import load_mission
    from flycam_sitl.apps.campaign.autopilot import Autopilot, Feeding
    from flycam_sitl.apps.campaign.engine import Reference, simulate

    m = load_mission(ROOT / "mission" / f"{mission_name}.toml")
    field = "ardupilot_params" if autopilot == "ardupilot" else "autopilot_params"
    m = dataclasses.replace(m, **{field: tuple((dict(getattr(m, field)) | params).items())})
    af = load_airframe(m.airframe_path)
    limit = _tilt_limit(autopilot, m, af)
    t0 = time.perf_counter()
    r = simulate(m, count=runs, record_positions=True,
                 feeding=Feeding(Autopilot(autopilot), SetpointKind(setpoint), lead))  # fmt: skip
    wall = time.perf_counter() - t0
    half = r.dist.shape[1] // 2
    a_goal = np.linalg.norm(Reference.of(m).goals.a[..., :2], axis=-1)  # (K+1, N)
    need = np.degrees(np.arctan(a_goal / G))
    assert r.att is not None
    tilt = np.degrees(np.arccos(np.clip(r.att[..., 2, 2], -1.0, 1.0)))  # (R, K+1, N)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        conv = float(np.nanmean(r.converge_s))
    return {
        "row": name, "autopilot": autopilot, "setpoint": setpoint, "accel_lead_s": lead, "params": params,
        "tilt_limit_deg": limit, "goal_acc_max": float(a_goal.max()), "tilt_needed_max_deg": float(need.max()),
        "need_over_limit_2nd_half": float(np.mean(need[half:] > limit)), "tilt_max_deg": float(tilt.max()),
        "at_limit_2nd_half": float(np.mean(tilt[:, half:] > limit - 0.5)) if limit < 90.0 else 0.0,
        "time_to_tol_s": None if math.isnan(conv) else conv,
        "runs_within_tol_at_end": float(np.mean(np.all(r.final_err < m.converge_m, axis=1))),
        "median_error_2nd_half_m": float(np.median(r.dist[:, half:])),
        "views_2nd_half": float(r.views[:, half:].mean()), "wall_s": round(wall, 1),
    }  # fmt: skip


def markdown(d: dict[str, Any]) -> str:
    t = "never" if d["time_to_tol_s"] is None else f"{d['time_to_tol_s']:.2f}"
    return (f"| {d['row']} | {d['tilt_limit_deg']:.0f} | {d['goal_acc_max']:.1f} / {d['tilt_needed_max_deg']:.0f} "
            f"/ {d['need_over_limit_2nd_half']:.0%} | {d['tilt_max_deg']:.0f} | {d['at_limit_2nd_half']:.0%} | {t} "
            f"| {d['runs_within_tol_at_end']:.0%} | {d['median_error_2nd_half_m']:.3f} | {d['views_2nd_half']:.2f} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--mission", default="fc8_sinusoid")
    args = ap.parse_args()
    cal = Calibration.measure()
    print("| row | tilt limit (deg) | slot's max |a_g| (m/s^2) / tilt it needs (deg) / 10-20 s over the limit "
          "| max tilt (deg) | 10-20 s at the limit | time to 0.25 m (s) | runs within 0.25 m at the end "
          "| median error 10-20 s (m) | views 10-20 s |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for spec in ROWS:
        d = row(*spec, args.mission, args.runs)
        rows.append(d)
        print(markdown(d), flush=True)
    cal = cal.again()
    print(json.dumps({"benchmark": "autopilot_sinusoid", "mission": args.mission, "runs": args.runs, "rows": rows,
                      "calibration": cal.as_dict()}), file=sys.stdout)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
