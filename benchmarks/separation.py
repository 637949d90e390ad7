"""Offline trace of the full stack's separation margin (issue 12 section 3): the formation law in closed loop with
the vehicle the way `fly` flies it, without the transport's real-time noise.

Per law step (dk) the law sees the cameras' states (optionally ``--lag`` seconds old for the neighbours and/or the own
state, what the agents' telemetry and Zenoh ages give), and its command goes either straight to the Lee controller
(``--loop lee``: the campaign kernel) or through PX4's position-control envelope (``--loop px4``: core/pos_control.py
with the mission's [autopilot_params], the "va" setpoint the agents send: velocity + acceleration, propagated) at the
fleet's 100 Hz frame in front of Lee. Starts from the campaign's draw of run ``--run`` (hovering at rest) or from a
`fly` truth.npz at the target's start (``--truth DIR``). Prints the closest pass: time, pair, distance, closing speed.

    python benchmarks/separation.py mission/lattice48_straight.toml --loop px4
    python benchmarks/separation.py mission/lattice48_straight.toml --loop px4 --truth out/lattice48_straight
    python benchmarks/separation.py mission/lattice48_straight.toml --loop px4 --delay 0.06 --lag 0.08 --predict full
    python benchmarks/separation.py mission/lattice48_straight.toml --stop   # T and A of each loop (docs/science.md)
    python benchmarks/separation.py mission/lattice48_straight.toml --tlogs out/lattice48_straight  # setpoint timing
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.mission import Mission, load_mission
from flycam_sitl.apps.agent.sensing import ahead
from flycam_sitl.apps.campaign.engine import Reference, initial_state, team_goals
from flycam_sitl.core.formation import Neighbours, formation_command
from flycam_sitl.core.metrics import pair_distances
from flycam_sitl.core.pos_arrays import EnvelopeCommand, EnvelopeMemory, EnvelopeMode
from flycam_sitl.core.pos_control import pos_control_inplace
from flycam_sitl.core.pos_params import PosControlParams
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.sim import advance_inplace
from flycam_sitl.core.state import VehicleState
from flycam_sitl.core.target import target_state

F64 = NDArray[np.float64]
FRAME_DT = 0.01  # the SITL fleet's frame (envelope rate)


@dataclass(frozen=True)
class Closest:
    t: float
    i: int
    j: int
    dist: float
    closing: float  # m/s, > 0 approaching


def state_from_truth(truth: Path, mission: Mission, t0: float | None) -> tuple[VehicleState, float]:
    """The vehicles' state in truth.npz at the first sample at or after the target's start."""
    z = np.load(truth / "truth.npz")
    t = z["t"]
    k = int(np.searchsorted(t, 0.0 if t0 is None else t0))  # truth's t is mission time (0: the target starts)
    x = z["x"][k]
    lo = max(k - 1, 0)
    v = (z["x"][k + 1] - z["x"][lo]) / (t[k + 1] - t[lo])
    st = VehicleState.hovering(x, 4.34, 9.81)
    st.v[:] = v
    if "R" in z:
        st.R[:] = z["R"][k]
    return st, float(t[k])


def envelope_params(mission: Mission, af: object, n: int) -> F64:
    p = PosControlParams.for_airframe(af, n)  # type: ignore[arg-type]
    for name, value in mission.autopilot_params:
        getattr(p, name)[:] = value
    return p.packed()


@dataclass(frozen=True)
class Transport:
    """What the full stack adds between the law and the vehicle: the age of the neighbours' states (s), of the own
    state at the instant the setpoint takes effect (s: telemetry age + setpoint latency), and the share of law ticks
    an agent misses (its vehicle keeps the last setpoint, propagated)."""

    lag_nb: float = 0.0
    delay: float = 0.0
    drop: float = 0.0
    seed: int = 0
    stall: float = 0.0  # per law tick, the chance that a host (half the cameras, like --agent-hosts 2) stalls
    stall_ticks: int = 8  # for up to this many ticks (uniform 2..stall_ticks): no setpoint from any of its agents
    predict: str = "none"  # what the agent moves to the effect time: "none", "pos" (x += v d), "full" (+ v += a d)


def _law(mission: Mission, ref: Reference, k: int, own: tuple[F64, F64, F64], nb: tuple[F64, F64],
         lag_nb: float, h: float = 0.0) -> tuple[F64, F64, Setpoint]:
    """The law at step k (evaluated at t_k + h) from the own state ``own`` and the neighbours' ``nb`` states
    ``lag_nb`` old."""
    xo, vo, ro = own
    xn, vn = nb
    n = xo.shape[0]
    rel_pos = (xn + vn * lag_nb)[None, None, :, :] - xo[None, :, None, :]  # extrapolated to now (sensing.py)
    rel_vel = vn[None, None, :, :] - vo[None, :, None, :]
    d2 = np.sum(rel_pos * rel_pos, axis=-1)
    valid = (d2 <= mission.law.rho ** 2) & ~np.eye(n, dtype=bool)[None]
    t = k * mission.dk + h
    tgt = target_state(mission.target, np.array([t]))
    c = formation_command(t, xo[None], vo[None], ro[None], team_goals(mission, tgt),
                          Neighbours(rel_pos, rel_vel, valid), tgt.heading, mission.law)
    return c.v_d[0], c.a_d[0], c.setpoint()


def _ahead(now: tuple[F64, F64, F64], prev: tuple[F64, F64, F64], h: float, dk: float,
           kind: str) -> tuple[F64, F64]:
    if kind == "none" or h <= 0.0:
        return now[0], now[1]
    if kind == "pos":
        return now[0] + now[1] * h, now[1]
    return ahead(now[0], now[1], (now[1] - prev[1]) / dk, h)  # the agent's rule (sensing.py), exact states


def _predicted_law(mission: Mission, ref: Reference, k: int, tr: Transport, own: tuple[tuple[F64, F64, F64], ...],
                   nb: tuple[tuple[F64, F64, F64], ...]) -> tuple[F64, F64, Setpoint]:
    dk = mission.dk
    if tr.predict == "none":
        return _law(mission, ref, k, own[0], nb[0][:2], tr.lag_nb)
    xo, vo = _ahead(own[0], own[1], tr.delay, dk, tr.predict)
    xn, vn = _ahead(nb[0], nb[1], tr.lag_nb + tr.delay, dk, tr.predict)
    return _law(mission, ref, k, (xo, vo, own[0][2]), (xn, vn), 0.0, tr.delay)


def fly(mission: Mission, state: VehicleState, loop: str, tr: Transport,
        duration: float) -> tuple[Closest, F64, F64]:
    af = load_airframe(mission.airframe_path)
    packed = af.packed()
    n = mission.formation.cameras
    ref = Reference.of(mission)
    dk = mission.dk
    steps = min(mission.steps, int(round(duration / dk)))
    frames = int(round(dk / FRAME_DT))
    sub = int(round(FRAME_DT / mission.dt))
    delay_f = int(round(tr.delay / FRAME_DT))
    cmd_env = EnvelopeCommand.create(n)
    cmd_env.mode[:] = EnvelopeMode.OFFBOARD
    cmd_env.pos[:] = np.nan
    cmd_env.vel_used[:] = 1.0
    mem = EnvelopeMemory.create(n)
    prm = envelope_params(mission, af, n)
    sp = Setpoint.zeros(n)
    rng = np.random.default_rng(tr.seed)
    stalled = [0, 0]
    hist: deque[tuple[F64, F64, F64]] = deque(maxlen=64)
    pending: deque[tuple[int, NDArray[np.bool_], F64, F64, Setpoint]] = deque()
    best = Closest(0.0, 0, 0, np.inf, 0.0)
    min_sep = np.empty(steps * frames)
    iu = np.triu_indices(n, 1)
    xs = np.empty((steps + 1, n, 3))
    xs[0] = state.x
    for f in range(steps * frames):
        hist.append((state.x.copy(), state.v.copy(), state.R.copy()))
        if f % frames == 0:
            k = f // frames
            q = min(int(round(tr.lag_nb / FRAME_DT)), len(hist) - 1)
            nb, nb_prev = hist[-1 - q], hist[-1 - min(q + frames, len(hist) - 1)]
            own, own_prev = hist[-1], hist[-1 - min(frames, len(hist) - 1)]
            fresh = rng.random(n) >= tr.drop if k > 0 else np.ones(n, bool)
            for host in range(2):
                if stalled[host] > 0:
                    stalled[host] -= 1
                elif k > 0 and rng.random() < tr.stall:
                    stalled[host] = int(rng.integers(2, tr.stall_ticks + 1))
                if stalled[host] > 0:
                    fresh[host * n // 2:(host + 1) * n // 2] = False
            pending.append((f + delay_f, fresh, *_predicted_law(mission, ref, k, tr, (own, own_prev), (nb, nb_prev))))
        while pending and pending[0][0] <= f:
            _, fresh, v_d, a_d, lee = pending.popleft()
            sp.data[fresh] = lee.data[fresh]
            if loop == "lee":  # x_d = x_i where it takes effect (the "va" anchoring)
                sp.x_d[fresh] = state.x[fresh]
            cmd_env.vel[fresh] = v_d[fresh]
            if loop == "px4-pva":  # "pva": the position x_d too (the law's x_i, as old as the state it came from)
                cmd_env.pos[fresh] = lee.x_d[fresh]
                cmd_env.pos_used[fresh] = 1.0
            cmd_env.acc[fresh] = a_d[fresh]
        if loop != "lee":
            cmd_env.pos[:] += cmd_env.vel * FRAME_DT + 0.5 * cmd_env.acc * FRAME_DT**2  # NaN (unused) stays NaN
            cmd_env.vel[:] += cmd_env.acc * FRAME_DT  # the fleet propagates before each frame
            pos_control_inplace(state, cmd_env, sp, prm, mem, FRAME_DT, sp)
        advance_inplace(state, sp, packed, mission.dt, sub, True)
        dd = pair_distances(state.x[None])[0][iu]
        a = int(np.argmin(dd))
        min_sep[f] = dd[a]
        if dd[a] < best.dist:
            i, j = int(iu[0][a]), int(iu[1][a])
            u = (state.x[j] - state.x[i]) / dd[a]
            best = Closest((f + 1) * FRAME_DT, i, j, float(dd[a]), float(-np.dot(u, state.v[j] - state.v[i])))
        if (f + 1) % frames == 0:
            xs[(f + 1) // frames] = state.x
    return best, min_sep, xs


def stop_distance(mission: Mission, loop: str, s0: float, v_cmd: float) -> tuple[float, float]:
    """One vehicle flying at s0 m/s (north) commanded to v_cmd: (speed when commanded, distance to standstill)."""
    af = load_airframe(mission.airframe_path)
    packed = af.packed()
    st = VehicleState.hovering(np.array([[0.0, 0.0, -10.0]]), af.mass, af.gravity)
    env = EnvelopeCommand.create(1)
    env.mode[:] = EnvelopeMode.OFFBOARD
    env.pos[:] = np.nan
    env.vel_used[:] = 1.0
    mem = EnvelopeMemory.create(1)
    prm = envelope_params(mission, af, 1)
    sp = Setpoint.position(st.x.copy(), np.zeros((1, 3)), np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]),
                           propagate=True)
    sub = int(round(FRAME_DT / mission.dt))
    law_frames = int(round(mission.dk / FRAME_DT))
    x0 = v0 = 0.0
    for f in range(800):
        if f == 400:
            x0, v0 = float(st.x[0, 0]), float(st.v[0, 0])
        if f % law_frames == 0:  # the law re-anchors its reference at the camera every dk (x_d = x_i)
            v = s0 if f < 400 else v_cmd
            env.vel[:] = sp.v_d[:] = [v, 0.0, 0.0]
            sp.x_d[:] = st.x
            sp.a_d[:] = 0.0
        if loop == "px4":
            pos_control_inplace(st, env, sp, prm, mem, FRAME_DT, sp)
        advance_inplace(st, sp, packed, mission.dt, sub, True)
        if f >= 400 and st.v[0, 0] <= 0.0:
            break
    return v0, float(st.x[0, 0]) - x0


def stop_fit(mission: Mission, loop: str, v_cmd: float) -> tuple[float, float]:
    """Reaction lag T (s) and deceleration A (m/s^2) of one camera fitted to d = s T + s^2 / 2A over s = 1..4 m/s
    (what forces.braking_velocity assumes of a pair with the pair's 2A)."""
    rows = np.array([stop_distance(mission, loop, s, v_cmd) for s in (1.0, 2.0, 3.0, 4.0)])
    v, d = rows[:, 0], rows[:, 1]
    t_lag, inv_a = np.linalg.lstsq(np.stack([v, 0.5 * v * v], axis=1), d, rcond=None)[0]
    return float(t_lag), float(1.0 / inv_a)


def setpoint_timing(out: Path, ids: list[int]) -> list[dict[str, float]]:
    """From a `fly` output's tlogs (the vehicle side): per vehicle, how late each SET_POSITION_TARGET_LOCAL_NED of
    the mission came (the vehicle time of the last LOCAL_POSITION_NED it had sent before the setpoint arrived minus
    the setpoint's stamp: a multiple of the telemetry period) and the share of law ticks with a setpoint."""
    from pymavlink import mavutil

    t0 = float(json.loads((out / "metrics.json").read_text())["target_t0_sim_s"])
    rows = []
    for i in ids:
        log = mavutil.mavlink_connection(str(out / "tlogs" / f"vehicle_{i + 1:03d}.tlog"))
        sent, late, stamps = 0.0, [], []
        while (msg := log.recv_match(type=["LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"])) is not None:
            if msg.get_type() == "LOCAL_POSITION_NED":
                sent = msg.time_boot_ms / 1000.0
            elif msg.time_boot_ms / 1000.0 > t0:
                stamps.append(msg.time_boot_ms / 1000.0)
                late.append(sent - stamps[-1])
        lat, gaps = np.array(late), np.diff(stamps)
        rows.append({"vehicle": i, "late_median_s": float(np.median(lat)), "late_p99_s": float(np.percentile(lat, 99)),
                     "late_max_s": float(lat.max()), "gap_max_s": float(gaps.max()),
                     "ticks_with_setpoint": len(set(np.round(np.array(stamps) / 0.04))) / (np.ptp(stamps) / 0.04 + 1)})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mission")
    ap.add_argument("--loop", choices=("lee", "px4", "px4-pva"), default="lee")
    ap.add_argument("--lag", type=float, default=0.0, help="age of the neighbours' states (s)")
    ap.add_argument("--delay", type=float, default=0.0, help="own state age when its setpoint takes effect (s)")
    ap.add_argument("--drop", type=float, default=0.0, help="share of law ticks an agent misses")
    ap.add_argument("--stall", type=float, default=0.0, help="chance per tick that a host of half the agents stalls")
    ap.add_argument("--stall-ticks", type=int, default=8, help="longest stall (law ticks)")
    ap.add_argument("--predict", choices=("none", "pos", "full"), default="none",
                    help="the agent moves its inputs to the instant its setpoint takes effect")
    ap.add_argument("--run", type=int, default=0)
    ap.add_argument("--truth", type=Path, default=None)
    ap.add_argument("--t0", type=float, default=None, help="target start in truth time (default: metrics.json)")
    ap.add_argument("--duration", type=float, default=25.0)
    ap.add_argument("--law", action="append", default=[], help="NAME=VALUE override of FormationParams")
    ap.add_argument("--save", type=Path, default=None, help="write the positions (t, x) at each law step here")
    ap.add_argument("--stop", action="store_true", help="only fit the reaction lag and deceleration of each loop")
    ap.add_argument("--tlogs", type=Path, default=None, help="only print the setpoint timing of this fly output")
    ap.add_argument("--ids", default="0,12,24,36", help="vehicles for --tlogs (comma list)")
    a = ap.parse_args(argv)
    if a.tlogs is not None:
        for row in setpoint_timing(a.tlogs, [int(i) for i in a.ids.split(",")]):
            print(json.dumps({"benchmark": "separation-timing", **{k: round(v, 3) for k, v in row.items()}}))
        return 0
    m = load_mission(a.mission)
    if a.stop:
        for loop in ("lee", "px4"):
            for v_cmd in (-3.0, -8.0):
                t_lag, acc = stop_fit(m, loop, v_cmd)
                print(json.dumps({"benchmark": "separation-stop", "loop": loop, "v_cmd": v_cmd,
                                  "T_s": round(t_lag, 3), "A_mps2": round(acc, 2)}))
        return 0
    if a.law:
        law = replace(m.law, **{kv.split("=")[0]: float(kv.split("=")[1]) for kv in a.law})
        m = replace(m, law=law)
    af = load_airframe(m.airframe_path)
    if a.truth is not None:
        st, tt = state_from_truth(a.truth, m, a.t0)
        print(f"start from {a.truth}/truth.npz at t={tt:.2f} s", file=sys.stderr)
    else:
        st = initial_state(m, af, m.seed, a.run, 1)
    tr = Transport(a.lag, a.delay, a.drop, a.run, a.stall, a.stall_ticks, a.predict)
    best, _sep, xs = fly(m, st, a.loop, tr, a.duration)
    print(json.dumps({"benchmark": "separation", "loop": a.loop, "lag": a.lag, "delay": a.delay, "drop": a.drop,
                      "stall": a.stall, "predict": a.predict, "run": a.run,
                      "law": a.law, "min_sep": round(best.dist, 3), "t": round(best.t, 2), "pair": [best.i, best.j],
                      "closing_mps": round(best.closing, 2)}))
    if a.save is not None:
        np.savez_compressed(a.save, t=np.arange(len(xs)) * m.dk, x=xs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
