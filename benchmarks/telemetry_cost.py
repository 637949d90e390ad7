"""CPU cost of the fleet frame with each telemetry encoder, in process (CPU time: robust on a loaded machine).

Per fleet size, two real Fleets (not started: no real-time loop; their links send to free ports on 127.0.0.1 where
nobody listens), one per ``--telemetry-encoder``, every vehicle armed and hovering at 5 m, default stream rates on
the API and GCS links. ``Fleet.step_frame`` (physics, bookkeeping, timers, telemetry encoding and the datagram sends)
is timed in chunks of 50 frames alternating between the two fleets, best chunk of each; plus the calibration of
benchmarks/calibration.py before and after. "core_percent_per_vehicle" is in benchmarks/fleet.py's terms (% of one
core per vehicle at the 100 Hz frame rate) but without the receive side (setpoints) and the loop's own overhead.

    python benchmarks/telemetry_cost.py [--sizes 1,25,100,300,1000] [--chunks 10]
"""

from __future__ import annotations

import argparse
import json
import time

from calibration import Basis, Calibration, normalised

from flycam_sitl.adapters.ports import free_address_plan
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.config import TelemetryEncoder

FRAME_HZ = 100.0
CHUNK = 50


def _fleet(n: int, encoder: TelemetryEncoder) -> Fleet:
    plan = free_address_plan(n)
    cfg = FleetConfig(vehicles=n, base_port=plan.base_port, gcs_port=plan.gcs_port,
                      api_local_base=plan.api_local_base, gcs_local_base=plan.gcs_local_base,
                      speed=float("inf"), telemetry_encoder=encoder)  # fmt: skip
    fleet = Fleet(cfg)
    for _ in range(110):  # through the preflight window
        fleet.step_frame()
    for v in fleet.vehicles:
        v.arm()
        v.personality.takeoff(5.0)
    for _ in range(300):  # climbing, then hovering
        fleet.step_frame()
    return fleet


def measure(n: int, chunks: int) -> dict[str, object]:
    fleets = {e: _fleet(n, e) for e in TelemetryEncoder}
    try:
        best = {e: float("inf") for e in fleets}
        for _ in range(chunks):
            for e, fleet in fleets.items():
                t0 = time.process_time()
                for _ in range(CHUNK):
                    fleet.step_frame()
                best[e] = min(best[e], (time.process_time() - t0) / CHUNK * 1e6)
        frames = {e.value: sum(lk.stats.frames_out for ls in f.links for lk in ls) for e, f in fleets.items()}
        batched = int(fleets[TelemetryEncoder.BATCHED].stream_queue.batched.sum())
        row: dict[str, object] = {"vehicles": n}
        for e in fleets:
            row[f"frame_us_{e.value}"] = round(best[e], 1)
            row[f"core_percent_per_vehicle_{e.value}"] = round(best[e] * FRAME_HZ / 1e4 / n, 4)
        row["pymavlink_over_batched"] = round(best[TelemetryEncoder.PYMAVLINK] / best[TelemetryEncoder.BATCHED], 2)
        row["share_of_frames_batched"] = round(batched / max(frames["batched"], 1), 3)
        return row
    finally:
        for fleet in fleets.values():
            fleet.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1,25,100,300,1000")
    ap.add_argument("--chunks", type=int, default=10)
    args = ap.parse_args()
    cal = Calibration.measure()
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        row = measure(n, args.chunks)
        rows.append(row)
        print(json.dumps(row), flush=True)
    cal = cal.again()
    print(cal.line())
    shares = {f"{k}_{r['vehicles']}": float(r[k]) / 100.0 for r in rows  # type: ignore[arg-type]
              for k in ("core_percent_per_vehicle_pymavlink", "core_percent_per_vehicle_batched")}  # fmt: skip
    print(json.dumps({"benchmark": "telemetry_cost", "rows": rows, **normalised(cal, Basis.PYTHON, shares=shares)}))


if __name__ == "__main__":
    main()
