"""Fidelity to the real firmware: each recorded script (tests/data/reference/) flown against the SITL, figure by figure.

Per autopilot and estimate (default, ``--noise sih``): the table real runs / ours / ratio / box / verdict
(flycam_sitl/testing/fidelity; docs/fidelity.md). PX4 from :mod:`flycam_sitl.testing.fidelity.px4`; ArduCopter from
``flycam_sitl.testing.fidelity.ardupilot.measure(noise)`` when that module exists. The figures are in vehicle time,
so they do not depend on the machine; the calibration line says how loaded it was. Last line: JSON.

    python benchmarks/fidelity.py [--speed 2] [--noise none,sih] [--autopilot px4,ardupilot]
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import time
from collections.abc import Callable

from calibration import Calibration

from flycam_sitl.testing.fidelity.figure import Figure, table


def _px4(noise: str, speed: float) -> list[Figure]:
    from flycam_sitl.testing.fidelity import px4

    return px4.measure(noise, speed)


def _ardupilot(noise: str, speed: float) -> list[Figure] | None:
    try:
        module = importlib.import_module("flycam_sitl.testing.fidelity.ardupilot")
    except ModuleNotFoundError:
        return None
    result: list[Figure] = module.measure(noise)
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speed", type=float, default=2.0, help="SITL speed (figures are in vehicle time)")
    ap.add_argument("--noise", default="none,sih", help="estimate noise presets, comma-separated")
    ap.add_argument("--autopilot", default="px4,ardupilot", help="autopilots, comma-separated")
    args = ap.parse_args()
    if not (args.speed > 0 and math.isfinite(args.speed)):
        ap.error(f"--speed must be a finite number > 0, got {args.speed}")
    cal = Calibration.measure()
    fly: dict[str, Callable[[str, float], list[Figure] | None]] = {"px4": _px4, "ardupilot": _ardupilot}
    summary: dict[str, object] = {}
    for autopilot in [a.strip() for a in args.autopilot.split(",") if a.strip()]:
        if autopilot not in fly:
            ap.error(f"--autopilot: unknown {autopilot!r} (px4, ardupilot)")
        for noise in [n.strip() for n in args.noise.split(",") if n.strip()]:
            t0 = time.monotonic()
            figures = fly[autopilot](noise, args.speed)
            if figures is None:
                print(f"\n{autopilot}: skipped (flycam_sitl.testing.fidelity.{autopilot} is not there yet)")
                break
            judged = [f for f in figures if f.tolerance != "info"]
            out = [f"{f.phase}: {f.name}" for f in judged if not f.inside()]
            print(f"\n{autopilot}, noise {noise}: {len(judged) - len(out)}/{len(judged)} figures inside their box "
                  f"({time.monotonic() - t0:.0f} s wall)")  # fmt: skip
            print(table(figures))
            summary[f"{autopilot}/{noise}"] = {"inside": len(judged) - len(out), "judged": len(judged), "out": out}
    cal = cal.again()
    print("\n" + cal.line())
    print(json.dumps({"benchmark": "fidelity", "speed": args.speed, "results": summary,
                      "calibration": cal.as_dict()}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
