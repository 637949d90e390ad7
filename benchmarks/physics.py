"""Physics + Lee controller throughput of the batched core (issue 2).

For each batch size B the vehicles fly a POSITION setpoint (a 2 m step, propagated) and we time ``advance_inplace``
called once per physics step (dt = 2 ms), i.e. the cost a fleet pays per tick including the Python call overhead,
and also with 20 steps per call (the campaign's pattern: one call per formation step dk = 0.04 s).
Prints one JSON object on its last line, with the calibration of benchmarks/calibration.py (numba kernel basis)
measured before and after, and the throughputs per calibration-second.

    python benchmarks/physics.py [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from calibration import Basis, Calibration, normalised
from progress import steps

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.sim import advance_inplace
from flycam_sitl.core.state import VehicleState

ROOT = Path(__file__).resolve().parents[1]
BATCHES = (1, 12, 120, 1200, 12000)


def _fleet(batch: int, mass: float, gravity: float) -> tuple[VehicleState, Setpoint]:
    rng = np.random.default_rng(0)
    x = rng.uniform(-10, 10, (batch, 3))
    x[:, 2] = -5.0
    state = VehicleState.hovering(x, mass, gravity)
    target = x + np.array([2.0, -1.0, -2.0])
    sp = Setpoint.position(target, v_d=np.zeros((batch, 3)), propagate=True)
    return state, sp


def measure(batch: int, steps_per_call: int, seconds: float, packed: np.ndarray, mass: float, g: float) -> float:
    """Best observed vehicle-steps per second over repeated timing windows."""
    state, sp = _fleet(batch, mass, g)
    cmd = np.empty((batch, 4))
    wr = np.empty((batch, 4))
    sat = np.empty(batch, dtype=np.bool_)
    advance_inplace(state, sp, packed, 0.002, steps_per_call, True, None, cmd, wr, sat)  # compile / warm
    best = 0.0
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        calls = max(1, int(20000 / (batch * steps_per_call)))
        t0 = time.perf_counter()
        for _ in range(calls):
            advance_inplace(state, sp, packed, 0.002, steps_per_call, True, None, cmd, wr, sat)
        dt = time.perf_counter() - t0
        best = max(best, calls * steps_per_call * batch / dt)
    assert np.all(state.is_finite())
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="timing window per configuration")
    ap.add_argument("--airframe", default=str(ROOT / "vehicles" / "lee2010.toml"))
    args = ap.parse_args()
    cal = Calibration.measure()
    print(cal.line(), flush=True)
    af = load_airframe(args.airframe)
    packed = af.packed()
    per_batch: dict[str, dict[str, float]] = {}
    for batch in steps(BATCHES, "physics", "batch "):
        one = measure(batch, 1, args.seconds, packed, af.mass, af.gravity)
        twenty = measure(batch, 20, args.seconds, packed, af.mass, af.gravity)
        per_batch[str(batch)] = {
            "vehicle_steps_per_s": round(one),
            "us_per_step": round(batch / one * 1e6, 2),
            "vehicle_steps_per_s_20_per_call": round(twenty),
        }
        print(f"B={batch:>6}: {one / 1e6:7.2f} M vehicle-steps/s ({batch / one * 1e6:9.2f} us/step), "
              f"{twenty / 1e6:7.2f} M with 20 steps per call", flush=True)
    best = max(v["vehicle_steps_per_s"] for v in per_batch.values())
    best20 = max(v["vehicle_steps_per_s_20_per_call"] for v in per_batch.values())
    cal = cal.again()
    norm = normalised(cal, Basis.NUMBA, rates={"vehicle_steps": best, "vehicle_steps_20_per_call": best20,
                                               "vehicle_steps_batch_12": per_batch["12"]["vehicle_steps_per_s"]})
    print(cal.line())
    print(f"best: {best * cal.seconds(Basis.NUMBA) / 1e6:.2f} M vehicle-steps per calibration-second "
          f"({best20 * cal.seconds(Basis.NUMBA) / 1e6:.2f} M with 20 steps per call)")
    print(json.dumps({"benchmark": "physics", "dt_s": 0.002, "airframe": af.name, "vehicle_steps_per_s": best,
                      "vehicle_steps_per_s_20_per_call": best20, "us_per_step_batch_12": per_batch["12"]["us_per_step"],
                      "batches": per_batch, **norm}))


if __name__ == "__main__":
    main()
