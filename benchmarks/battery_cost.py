"""CPU cost of the battery model in the fleet's frame, in process (CPU time, robust on a loaded machine): a real
Fleet (not started: no I/O), every vehicle armed and hovering in Hold, ``Fleet.step_frame`` timed with and without the
battery stage (FleetBattery.step: core/battery.py over the whole fleet, the warning levels) and the stage alone.
Prints one JSON object per fleet size and a summary last; "core_percent_per_vehicle" is in benchmarks/fleet.py's
terms (% of one core per vehicle at the default 100 Hz frame rate).

    python benchmarks/battery_cost.py [--sizes 1,10,100] [--frames 2000]
"""

from __future__ import annotations

import argparse
import json
import time

from flycam_sitl.apps.sitl import Fleet, FleetConfig

FRAME_HZ = 100.0


def _cpu_us(fn, frames: int) -> float:  # type: ignore[no-untyped-def]
    t0 = time.process_time()
    for _ in range(frames):
        fn()
    return (time.process_time() - t0) / frames * 1e6


def measure(n: int, frames: int) -> dict[str, float]:
    cfg = FleetConfig(vehicles=n, gcs_port=0, base_port=47000, api_local_base=48000, speed=float("inf"))
    fleet = Fleet(cfg)
    try:
        for _ in range(110):  # through the preflight window
            fleet.step_frame()
        for v in fleet.vehicles:
            v.arm()
            v.personality.takeoff(5.0)
        for _ in range(800):  # climb and hover
            fleet.step_frame()
        stage = fleet.battery.step
        with_battery = _cpu_us(fleet.step_frame, frames)
        fleet.battery.step = lambda dt: None  # type: ignore[method-assign]
        without = _cpu_us(fleet.step_frame, frames)
        fleet.battery.step = stage  # type: ignore[method-assign]
        alone = _cpu_us(lambda: stage(fleet.frame_dt), frames)
        return {"vehicles": n, "frame_us": round(with_battery, 1), "frame_us_without": round(without, 1),
                "battery_us": round(alone, 2), "battery_us_per_vehicle": round(alone / n, 3),
                "frame_increase_percent": round(100.0 * alone / without, 2),
                "core_percent_per_vehicle": round(alone * FRAME_HZ / 1e4 / n, 4)}  # fmt: skip
    finally:
        fleet.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1,10,100")
    ap.add_argument("--frames", type=int, default=2000)
    args = ap.parse_args()
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        row = measure(n, args.frames)
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"benchmark": "battery_cost", "rows": rows}))


if __name__ == "__main__":
    main()
