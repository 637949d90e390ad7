"""CPU cost of the position-control envelope in the fleet's frame, in process (robust on a loaded machine: CPU time,
not wall time): per vehicle, the physics frame (advance_inplace, 5 steps) with and without the envelope stage in
front, all vehicles hovering in AUTO (Hold) or OFF. Prints one JSON object per fleet size and a summary last.

    python benchmarks/envelope_cost.py [--sizes 10,50,200] [--frames 2000]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.apps.sitl.arrays import FleetArrays
from flycam_sitl.core.sim import advance_inplace
from flycam_sitl.core.state import VehicleState

DT, STEPS, FRAME = 0.002, 5, 0.01


def frame_cost(n: int, frames: int, envelope: bool) -> float:
    """CPU microseconds per frame for n vehicles."""
    af = load_airframe("x500")
    x = np.zeros((n, 3))
    x[:, 2] = -10.0
    a = FleetArrays(VehicleState.hovering(x, af.mass, af.gravity, np.zeros(n)), af)
    for b in range(n):
        a.envelope.enabled[b] = envelope
        a.hold(b)
    for _ in range(50):  # compile and settle
        a.envelope_frame(FRAME)
        advance_inplace(a.state, a.setpoint, a.params[0], DT, STEPS, True)
    t0 = time.process_time()
    for _ in range(frames):
        a.envelope_frame(FRAME)
        advance_inplace(a.state, a.setpoint, a.params[0], DT, STEPS, True)
    return (time.process_time() - t0) / frames * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,50,200")
    ap.add_argument("--frames", type=int, default=2000)
    args = ap.parse_args()
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        off, on = frame_cost(n, args.frames, False), frame_cost(n, args.frames, True)
        row = {"vehicles": n, "frame_us_off": round(off, 1), "frame_us_on": round(on, 1),
               "envelope_us_per_vehicle": round((on - off) / n, 3),
               "physics_increase_percent": round(100.0 * (on - off) / off, 1)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"benchmark": "envelope_cost", "rows": rows}))


if __name__ == "__main__":
    main()
