"""Cost of encoding the periodic telemetry: pymavlink one message at a time vs the batched encoder (issue 12 §2).

One "frame" here packs every stream of PX4's default API-link set (telemetry.DEFAULT_RATES, rate > 0) for each of
N vehicles: the worst frame, where every stream is due at once (the SITL staggers them, so a real frame packs a
subset). pymavlink: per vehicle and stream, construct the message from Python values and ``msg.pack(mav)`` with the
link's seq (what Link.queue does after a builder). Batched: per stream one ``batch_encode.encode`` from (N,) numpy
columns plus ``.frames()`` (one bytes object per vehicle). Both unsigned and signed. Figures: best of ``--repeats``
frames, in us per message, and pymavlink / batched.

    python benchmarks/encode.py [--sizes 1,10,100,1000] [--repeats 5]

Prints one JSON object on its last line with the calibration of benchmarks/calibration.py (pure-Python basis: the
pymavlink path is interpreter-bound) measured before and after, and the figures in calibration units.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
from calibration import Basis, Calibration, normalised
from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mavlink

from flycam_sitl.adapters.mavlink import batch_encode as be
from flycam_sitl.adapters.mavlink.telemetry import DEFAULT_RATES, LINK_API, STREAMS

KEY = bytes(range(32))


def stream_classes() -> list[type]:
    rates = DEFAULT_RATES[LINK_API]
    return [mavlink.mavlink_map.get(mid) or apm.mavlink_map[mid] for mid, name, _ in STREAMS if rates.get(name, 0) > 0]


def columns(cls: type, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Plausible values: small ints (in range of every type), floats of a few metres."""
    lay = be.layout(cls)
    out = {}
    for f in lay.fields:
        shape = (n,) if f.count == 1 else (n, f.count)
        is_float = be.C_TYPES[f.ctype][1] is None
        out[f.name] = rng.normal(0.0, 5.0, shape) if is_float else rng.integers(0, 100, shape)
    return out


def _mavs(n: int, signed: bool) -> list[mavlink.MAVLink]:
    mavs = []
    for i in range(n):
        mav = mavlink.MAVLink(None, srcSystem=1 + i % 250, srcComponent=1)
        if signed:
            mav.signing.secret_key = KEY
            mav.signing.sign_outgoing = True
            mav.signing.timestamp = 1_000_000
        mavs.append(mav)
    return mavs


def time_pymavlink(work: list[tuple[type, dict[str, np.ndarray]]], n: int, signed: bool, repeats: int) -> float:
    mavs = _mavs(n, signed)
    rows = [(cls, [dict(zip(c, vals, strict=True)) for vals in zip(*(c[k].tolist() for k in c), strict=True)])
            for cls, c in work]  # fmt: skip
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for cls, per_vehicle in rows:
            for mav, kw in zip(mavs, per_vehicle, strict=True):
                cls(**kw).pack(mav)
                mav.seq = (mav.seq + 1) & 0xFF
        best = min(best, time.perf_counter() - t0)
    return best


def time_batched(work: list[tuple[type, dict[str, np.ndarray]]], n: int, signed: bool, repeats: int) -> float:
    seq = np.zeros(n, np.int64)
    sysid = 1 + np.arange(n) % 250
    stamp = np.full(n, 1_000_000, np.uint64)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for cls, cols in work:
            signing = be.Signing(KEY, 0, stamp) if signed else None
            be.encode(cls, cols, seq, sysid, 1, signing).frames()
            seq = (seq + 1) & 0xFF
            if signed:
                stamp = stamp + np.uint64(1)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1,10,100,1000")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    classes = stream_classes()
    cal = Calibration.measure()
    rng = np.random.default_rng(0)
    be.encode(classes[0], columns(classes[0], 2, rng), 0, 1, 1, be.Signing(KEY, 0, 1))  # compile the kernel
    results: list[dict[str, Any]] = []
    print(f"streams per vehicle: {len(classes)} ({', '.join(be.layout(c).name for c in classes)})")
    print(f"{'N':>5} {'signed':>6} {'pymavlink us/msg':>17} {'batched us/msg':>15} {'ratio':>6}")
    for n in sizes:
        work = [(cls, columns(cls, n, rng)) for cls in classes]
        msgs = n * len(classes)
        for signed in (False, True):
            py = time_pymavlink(work, n, signed, args.repeats) / msgs * 1e6
            bt = time_batched(work, n, signed, args.repeats) / msgs * 1e6
            results.append({"vehicles": n, "signed": signed, "pymavlink_us_per_msg": round(py, 3),
                            "batched_us_per_msg": round(bt, 3), "ratio": round(py / bt, 2)})
            print(f"{n:>5} {str(signed):>6} {py:>17.2f} {bt:>15.2f} {py / bt:>6.1f}")
    cal = cal.again()
    print(cal.line())
    # us per message / calibration s: "<..>_us_per_msg_cal" (the same on a machine twice as fast)
    durations = {f"{'signed' if r['signed'] else 'unsigned'}_{k}_{r['vehicles']}_us_per_msg": r[f"{k}_us_per_msg"]
                 for r in results for k in ("pymavlink", "batched")}  # fmt: skip
    print(json.dumps({"benchmark": "encode", "streams": [be.layout(c).name for c in classes], "results": results,
                      **normalised(cal, Basis.PYTHON, durations=durations)}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
