"""The SITL's team clock against its ground truth: one rule for the SITL and every reader of its truth.

A fleet started with ``utc_start`` (``sitl --utc-start``, FleetConfig.utc_start) reports, in SYSTEM_TIME and GPS
time, the UTC ``utc_start + t`` at sim time ``t`` (telemetry.py): that UTC is the team clock every agent and the
target stamp on (docs/agent.md "Time"). Its ground truth (apps/sitl/truth.py) is stamped with sim time. So a team
stamp (an agent's state, the target's t0) is the sim time ``utc - utc_start``, and the mission time of a truth sample
is its sim time minus the target's start in sim time. The SITL's telemetry, ``fly`` (apps/mission_run/runner.py),
the testing kit (testing/fleet.py) and the full-stack tests map with these.
"""

from __future__ import annotations


def utc_of(t_sim: float, utc_start: float) -> float:
    """The team clock (UTC) at sim time ``t_sim``."""
    return utc_start + t_sim


def sim_of(utc: float, utc_start: float) -> float:
    """The sim time of a team-clock stamp ``utc``."""
    return utc - utc_start


def mission_time(t_sim: float, target_t0_utc: float, utc_start: float) -> float:
    """The mission time (s since the target started) of a truth sample at sim time ``t_sim``; ``target_t0_utc``: the
    target's t0 as it publishes it (on the team clock)."""
    return t_sim - sim_of(target_t0_utc, utc_start)
