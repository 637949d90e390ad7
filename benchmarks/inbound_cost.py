"""CPU cost of the inbound path per setpoint, in process (CPU time: robust on a loaded machine).

Two real Fleets of N PX4 vehicles (not started: no real-time loop), one per ``--inbound``, every vehicle armed and in
OFFBOARD. Per round, every vehicle gets one SET_POSITION_TARGET_LOCAL_NED datagram (position + velocity + yaw, the
benchmark's and the formation agent's mask), handed to its link as the fleet's poll hands it (``Link._deliver``: parse
or batch split, route, validate, write the row) in polls of ``batch`` datagrams, the batched fleet flushing once per
poll. CPU time per setpoint, rounds alternated between the two fleets, best of ``--rounds``; plus the calibration of
benchmarks/calibration.py before and after.

    python benchmarks/inbound_cost.py [--sizes 100,300] [--batches 1,4,16,300] [--rounds 15]
"""

from __future__ import annotations

import argparse
import json
import math
import time

from calibration import Basis, Calibration, normalised
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink.modes import FlightMode
from flycam_sitl.adapters.ports import free_address_plan
from flycam_sitl.apps.sitl import Fleet, FleetConfig
from flycam_sitl.apps.sitl.config import InboundPath


def _fleet(n: int, inbound: InboundPath) -> Fleet:
    plan = free_address_plan(n)
    cfg = FleetConfig(vehicles=n, base_port=plan.base_port, gcs_port=0, api_local_base=plan.api_local_base,
                      gcs_local_base=plan.gcs_local_base, speed=math.inf, inbound=inbound)  # fmt: skip
    fleet = Fleet(cfg)
    for v in fleet.vehicles:
        v.armed = True
        v.mode = FlightMode.OFFBOARD
    return fleet


def _datagrams(fleet: Fleet, k: int) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    out = []
    for i, v in enumerate(fleet.vehicles):
        ph = 0.1 * k + i
        msg = mavlink.MAVLink_set_position_target_local_ned_message(
            0, v.sysid, 1, 1, 2496, 3 * math.cos(ph), 3 * math.sin(ph), -5.0, 0.6 * math.sin(ph), 0.6 * math.cos(ph),
            0.0, 0.0, 0.0, 0.0, 0.1 * i, 0.0)  # fmt: skip
        out.append(msg.pack(mav))
    return out


def _round(fleet: Fleet, data: list[bytes], batch: int) -> float:
    """CPU seconds to deliver one datagram to every vehicle, in polls of ``batch`` datagrams."""
    links = [links[0] for links in fleet.links]
    handlers = dict(fleet._handlers)
    addr = ("127.0.0.1", 1)
    t0 = time.process_time()
    for start in range(0, len(data), batch):
        for i in range(start, min(start + batch, len(data))):
            link = links[i]
            link._deliver(data[i], addr, handlers[link], 0.0)
        fleet.inbound.flush()
    return time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="100,300")
    ap.add_argument("--batches", default="1,4,16,300", help="datagrams per poll")
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args()
    cal = Calibration.measure()
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        fleets = {p: _fleet(n, p) for p in InboundPath}
        try:
            for batch in (min(int(b), n) for b in args.batches.split(",")):
                best = {p: math.inf for p in InboundPath}
                for k in range(args.rounds):
                    for p, fleet in fleets.items():
                        best[p] = min(best[p], _round(fleet, _datagrams(fleet, k), batch) / n)
                rows.append({"vehicles": n, "batch": batch,
                             "us_per_setpoint": {p.value: round(best[p] * 1e6, 2) for p in InboundPath},
                             "ratio": round(best[InboundPath.PYMAVLINK] / best[InboundPath.BATCHED], 2)})  # fmt: skip
                print(json.dumps(rows[-1]), flush=True)
        finally:
            for fleet in fleets.values():
                fleet.close()
    cal = cal.again()
    print(cal.line())
    durations = {f"us_per_setpoint_{p}_{r['vehicles']}_{r['batch']}": float(r["us_per_setpoint"][p])  # type: ignore[index]
                 for r in rows for p in ("pymavlink", "batched")}  # fmt: skip
    print(json.dumps({"benchmark": "inbound_cost", "rows": rows, **normalised(cal, Basis.PYTHON, durations=durations)}))


if __name__ == "__main__":
    main()
