"""Worst-case gap between two setpoints of one agent, as its vehicle sees them, with and without the setpoint
repeater (issue 23 item 6; docs/agent.md "A host that never stalls its vehicles").

Runs ``flycam-sitl fly MISSION --agent-hosts 1`` (every agent in ONE host process: one GIL, the worst case) twice,
``--setpoint-repeat 0`` and the default, with ``--load N`` busy processes of its own beside the machine's other load
(default 12: PX4's 1 s offboard timeout was lost on a real host at load 12), and reads every vehicle's tlog: the
wall time the SITL received each SET_POSITION_TARGET_LOCAL_NED from the target's start to the mission's end. Prints
per run the largest gap over all vehicles, the gaps over 0.5 s and over 1 s (PX4's COM_OF_LOSS_T), the agents' own
summary lines (law gaps vs gaps on the wire, repeats), the load average and the same-run calibration before and
after (benchmarks/calibration.py). Last line: one JSON object.

    python benchmarks/setpoint_gaps.py [--mission FILE] [--duration S] [--load N] [--speed K] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from calibration import Calibration  # noqa: E402


def _gaps(tlog: Path, t_from: float, t_to: float) -> np.ndarray:
    """Wall-time gaps (s) between the setpoints the vehicle of ``tlog`` received within [t_from, t_to]."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog))
    stamps = []
    try:
        while (msg := conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
            if t_from <= msg._timestamp <= t_to:
                stamps.append(msg._timestamp)
    finally:
        conn.close()
    return np.diff(np.array(stamps)) if len(stamps) > 1 else np.zeros(0)


def _run(args: argparse.Namespace, out: Path, repeat: float) -> dict[str, object]:
    cmd = [sys.executable, "-m", "flycam_sitl", "fly", args.mission, "--out", str(out), "--quiet", "--agent-hosts",
           "1", "--speed", str(args.speed), "--duration", str(args.duration), "--setpoint-repeat", str(repeat),
           "--startup-timeout", "600"]  # fmt: skip
    load0 = os.getloadavg()[0]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=3600)
    m = json.loads((out / "metrics.json").read_text())
    walls = m.get("wall_s", 0.0)
    # mission window in wall time: from the tlogs' own stamps, the last duration / rtf seconds before the end
    gaps = []
    for tlog in sorted((out / "tlogs").glob("vehicle_*.tlog")):
        from pymavlink import mavutil

        conn = mavutil.mavlink_connection(str(tlog))
        last = 0.0
        while (msg := conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
            last = msg._timestamp
        conn.close()
        span = float(m["duration_s"]) / max(float(m.get("real_time_factor", 1.0)), 1e-3)
        gaps.append(_gaps(tlog, last - span, last))
    allg = np.concatenate(gaps) if gaps else np.zeros(0)
    lines = [ln.split("setpoint stream: ", 1)[1] for p in sorted((out / "logs").glob("agents_*.log"))
             for ln in p.read_text().splitlines() if "setpoint stream:" in ln]  # fmt: skip
    law = [float(x) for ln in lines for x in re.findall(r"([0-9]+) ms between the law's", ln)]
    return {"setpoint_repeat_s": repeat, "exit": proc.returncode, "rtf": m.get("real_time_factor"),
            "wall_s": walls, "load_before": round(load0, 1), "load_after": round(os.getloadavg()[0], 1),
            "max_gap_s": round(float(allg.max()), 3) if len(allg) else None,
            "per_vehicle_max_gap_s": [round(float(g.max()), 3) if len(g) else None for g in gaps],
            "gaps_over_0_5_s": int((allg > 0.5).sum()), "gaps_over_1_s": int((allg > 1.0).sum()),
            "law_gap_max_s": max(law) / 1e3 if law else None, "agents": lines,
            "left_offboard": sum(1 for c in m.get("exit_codes", {}).values() if c == 3)}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default="mission/fc6_straight.toml")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--load", type=int, default=12, help="busy processes started beside the run (0: none)")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="setpoint_gaps_"))
    cal0 = Calibration.measure()
    print(f"calibration before: {cal0.line()}", flush=True)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    results = []
    try:
        for repeat in (0.0, 0.25):
            r = _run(args, out / f"repeat_{repeat:g}", repeat)
            results.append(r)
            print(f"setpoint repeat {repeat:g} s: largest gap {r['max_gap_s']} s (per vehicle "
                  f"{r['per_vehicle_max_gap_s']}), gaps > 0.5 s: {r['gaps_over_0_5_s']}, > 1 s: {r['gaps_over_1_s']}, "
                  f"law's largest gap {r['law_gap_max_s']} s, RTF {r['rtf']}, load {r['load_before']}-"
                  f"{r['load_after']}, left OFFBOARD: {r['left_offboard']}", flush=True)  # fmt: skip
    finally:
        for b in busy:
            b.kill()
            b.wait()
    cal1 = cal0.again()
    print(f"calibration after: {cal1.line()}", flush=True)
    print(json.dumps({"mission": args.mission, "load_processes": args.load, "runs": results,
                      "calibration_before": cal0.as_dict(), "calibration_after": cal1.as_dict()}))  # fmt: skip


if __name__ == "__main__":
    main()
