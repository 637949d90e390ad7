"""Spreads the chunks of a campaign over local processes (multiprocessing 'spawn') or a Dask cluster.

The split into chunks depends only on ``--runs`` and ``--chunk-runs``, never on the number of workers, and every
run draws from its own generator, so the results do not depend on where or in which order the chunks ran.
Workers return their arrays; only this process writes files (a Dask cluster needs no shared file system).
"""

from __future__ import annotations

import multiprocessing as mp
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flycam_sitl.adapters.config.airframe import load_airframe
from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.apps.campaign.autopilot import Feeding
from flycam_sitl.apps.campaign.engine import ChunkResult, simulate
from flycam_sitl.apps.campaign.store import write_chunk, write_meta
from flycam_sitl.core.airframe import Airframe


class SchedulerUnreachable(RuntimeError):
    """The Dask scheduler given by ``--scheduler`` could not be reached (the message says which and why)."""


@dataclass(frozen=True)
class Task:
    index: int  # mission index
    mission: Mission
    seed: int
    run_start: int
    count: int
    #: loaded here, not in the worker: a Dask worker on another machine has no access to the airframe file
    airframe: Airframe
    #: numba threads for the physics kernel of this chunk (1: the serial kernel; >1: prange over the batch)
    threads: int = 1
    #: the paper's Lee controller alone, or an autopilot's envelope fed as the agents feed it
    feeding: Feeding = Feeding()


def run_task(task: Task) -> tuple[int, ChunkResult, float]:
    """Worker entry point (module level so that spawn and Dask can pickle it)."""
    t0 = time.perf_counter()
    if task.threads > 1:
        import numba

        numba.set_num_threads(min(task.threads, numba.config.NUMBA_NUM_THREADS))
    chunk = simulate(task.mission, seed=task.seed, run_start=task.run_start, count=task.count,
                     airframe=task.airframe, parallel=task.threads > 1, feeding=task.feeding)
    return task.index, chunk, time.perf_counter() - t0


def plan(missions: list[Mission], runs: int, seed: int | None, chunk_runs: int, threads: int = 1,
         feeding: Feeding | None = None) -> list[Task]:  # fmt: skip
    tasks = []
    for i, m in enumerate(missions):
        s = m.seed if seed is None else seed
        af = load_airframe(m.airframe_path)
        for start in range(0, runs, chunk_runs):
            tasks.append(Task(i, m, s, start, min(chunk_runs, runs - start), af, threads, feeding or Feeding()))
    # biggest chunks first: better load balance
    return sorted(tasks, key=lambda t: -(t.count * t.mission.formation.cameras * t.mission.steps))


def _local(tasks: list[Task], workers: int) -> Iterator[tuple[int, ChunkResult, float]]:
    if workers <= 1:
        for t in tasks:
            yield run_task(t)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(processes=min(workers, len(tasks))) as pool:
        yield from pool.imap_unordered(run_task, tasks)


def _probe(address: str) -> None:
    """Fail at once on a tcp:// scheduler that refuses or does not resolve (Dask itself retries for 20 s)."""
    if not address.startswith("tcp://"):
        return
    host, _, port = address[len("tcp://"):].rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=10).close()
    except (OSError, ValueError) as exc:
        raise SchedulerUnreachable(f"cannot reach the Dask scheduler {address!r}: {exc}") from exc


def _dask(tasks: list[Task], address: str) -> Iterator[tuple[int, ChunkResult, float]]:
    from distributed import Client, as_completed

    _probe(address)
    try:
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise SchedulerUnreachable(f"cannot reach the Dask scheduler {address!r}: {exc}") from exc
    with client:
        futures = client.map(run_task, tasks, pure=False)
        for fut in as_completed(futures):
            yield fut.result()
            fut.release()


def run_campaign(
    missions: list[Mission],
    runs: int,
    out: Path,
    seed: int | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    chunk_runs: int = 100,
    progress: Callable[[int, str], None] | None = None,
    threads: int = 1,
    feeding: Feeding | None = None,
) -> dict[str, Any]:
    """Run every mission ``runs`` times, stream the chunks to ``out`` and write ``out/campaign.json``."""
    out.mkdir(parents=True, exist_ok=True)
    for m in missions:  # a re-run into the same directory must not mix in chunks of an earlier campaign
        for old in (out / "runs" / m.name).glob("chunk_*.npz"):
            old.unlink()
    feeding = feeding or Feeding()
    tasks = plan(missions, runs, seed, chunk_runs, threads, feeding)
    mission_wall = [0.0] * len(missions)
    t0 = time.perf_counter()
    source = _dask(tasks, scheduler) if scheduler else _local(tasks, workers)
    for index, chunk, wall in source:
        write_chunk(out, chunk)
        mission_wall[index] += wall
        if progress is not None:
            progress(chunk.runs, chunk.mission)
    wall_s = time.perf_counter() - t0
    vehicle_steps = sum(runs * m.formation.cameras * m.steps * m.substeps for m in missions)
    meta: dict[str, Any] = {
        "format": 1,
        "runs": runs,
        "seed": seed,
        "workers": workers,
        "threads": threads,
        "scheduler": scheduler,
        "chunk_runs": chunk_runs,
        "autopilot": feeding.autopilot.value,
        "setpoint": feeding.setpoint.value,
        "accel_lead_s": feeding.accel_lead_s,
        "wall_s": round(wall_s, 3),
        "vehicle_steps": vehicle_steps,
        "vehicle_steps_per_s": round(vehicle_steps / wall_s, 1) if wall_s > 0 else None,
        "physics_rate_hz": sorted({m.physics_rate_hz for m in missions}),
        "missions": [
            {
                "mission": m.name,
                "path": str(m.path),
                "trajectory": m.target.kind,
                "cameras": m.formation.cameras,
                "runs": runs,
                "seed": m.seed if seed is None else seed,
                "duration_s": m.duration_s,
                "dk_s": m.dk,
                "physics_rate_hz": m.physics_rate_hz,
                "epsilon_m": m.epsilon_m,
                "converge_m": m.converge_m,
                "collision_distance_m": m.collision_distance_m,
                "wall_s": round(mission_wall[i], 3),  # summed compute time of its chunks
            }
            for i, m in enumerate(missions)
        ],
    }
    write_meta(out, meta)
    return meta
