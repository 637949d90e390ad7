"""Cost of PX4's position-control envelope (core/pos_control.py) per vehicle per 100 Hz frame.

For batches of 1, 100 and 1000 vehicles (half OFFBOARD position steps, half AUTO goto) we time one
``pos_control_inplace`` call per frame, Python call included, against the physics it sits on (``advance_inplace``
with 5 steps of 2 ms per frame). The vehicle state is held fixed so that only the stage is timed; the best of
repeated windows is reported. Prints one JSON object on its last line.

    python benchmarks/pos_control.py [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.core.pos_control import EnvelopeCommand, EnvelopeMemory, pos_control_inplace
from flycam_sitl.core.pos_params import PosControlParams
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.sim import advance_inplace
from flycam_sitl.core.state import VehicleState

BATCHES = (1, 100, 1000)


def _best_us(call: Callable[[], None], batch: int, seconds: float) -> float:
    """Best observed microseconds per vehicle per call."""
    call()  # compile / warm
    best = float("inf")
    deadline = time.perf_counter() + seconds
    reps = max(1, 2000 // batch)
    while time.perf_counter() < deadline:
        t0 = time.perf_counter()
        for _ in range(reps):
            call()
        best = min(best, (time.perf_counter() - t0) / (reps * batch) * 1e6)
    return best


def measure(batch: int, seconds: float) -> dict[str, float]:
    af = load_airframe("x500")
    packed_af = af.packed()
    rng = np.random.default_rng(0)
    x = rng.uniform(-20, 20, (batch, 3))
    x[:, 2] = -10.0
    state = VehicleState.hovering(x, af.mass, af.gravity)
    params = PosControlParams.for_airframe(af, batch).packed()
    cmd = EnvelopeCommand.create(batch)
    for b in range(batch):
        tgt = (float(x[b, 0]) + 30.0, float(x[b, 1]), -10.0)
        (cmd.set_offboard(b, pos=tgt) if b % 2 == 0 else cmd.set_auto(b, tgt))
    mem = EnvelopeMemory.create(batch)
    base = Setpoint.position(x)
    out = Setpoint.zeros(batch)

    def stage() -> None:
        pos_control_inplace(state, cmd, base, params, mem, 0.01, out)

    stage()
    moving = state.copy()
    sp = out.copy()

    def physics() -> None:
        advance_inplace(moving, sp, packed_af, 0.002, 5)

    us_stage = _best_us(stage, batch, seconds)
    us_phys = _best_us(physics, batch, seconds)
    assert np.all(np.isfinite(out.data))
    return {"batch": batch, "stage_us_per_vehicle_frame": round(us_stage, 3),
            "physics_us_per_vehicle_frame": round(us_phys, 3), "ratio": round(us_stage / us_phys, 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="timing window per figure (s)")
    args = ap.parse_args()
    rows = []
    for batch in BATCHES:
        row = measure(batch, args.seconds)
        rows.append(row)
        print(f"batch {batch:5d}: envelope {row['stage_us_per_vehicle_frame']:8.3f} us/vehicle/frame, "
              f"physics (5 x 2 ms) {row['physics_us_per_vehicle_frame']:8.3f} us, ratio {row['ratio']:.3f}")
    print(json.dumps({"benchmark": "pos_control", "frame_hz": 100, "rows": rows}))


if __name__ == "__main__":
    main()
