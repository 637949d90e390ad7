"""What one agent is told: its camera, its vehicle's link and the mission (``flycam-sitl agent`` options, or a
line of an agent file: docs/agent-file-format.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.mavlink.geo import DEFAULT_HOME


@dataclass(frozen=True)
class AgentConfig:
    agent_id: int
    mavlink_url: str
    mission: Mission
    fleet: str
    sysid: int | None = None
    local_origin: tuple[float, float, float] | None = None  # position of the vehicle's LOCAL_NED origin (m)
    geo_origin: tuple[float, float, float] = DEFAULT_HOME  # origin of the mission frame
    takeoff_altitude: float | None = None  # m; default: seeded draw in the mission's [init] altitude range
    duration_s: float | None = None  # stop after this much mission time (None: run until signalled)
    connect_timeout_s: float = 60.0
    setpoint_kind: str = "va"  # "va": velocity + acceleration + yaw; "pva": plus position
    accel_lead_s: float = 0.0  # s: send a_d + lead * (da_d/dt), a stand-in for the jerk feed-forward MAVLink lacks
    compensate_latency: bool = True  # evaluate the law at the instant its setpoint takes effect (docs/agent.md)
    takeoff_timeout_s: float = 60.0  # vehicle s for arm + take-off accepted, and again for the climb
    offboard_timeout_s: float = 30.0  # vehicle s for OFFBOARD to show in the heartbeat
    signing_key: Path | None = None  # MAVLink 2 signing key file: sign every frame, drop unsigned ones
    setpoint_repeat_s: float = 0.25  # vehicle s without a setpoint: the repeater resends it (0: none; repeater.py)
