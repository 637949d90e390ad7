"""The fleet's position-control envelope (core/pos_control.py): its per-vehicle command, memory and parameters.

Owned by FleetArrays (apps/sitl/arrays.py), which writes a vehicle's envelope command whenever it writes its
setpoint row, and run once per frame by the fleet loop before the physics. The fleet setpoint array is both the
stage's base and its output: rows of vehicles whose envelope is OFF (switched off, disarmed, attitude/rate offboard)
are left as the row writers made them and propagate exactly as without the envelope.

Parameters reach the stage from a personality's parameter table through its ``envelope_map`` (autopilot parameter
name -> :class:`EnvelopeBinding`), so PX4 (MPC_*) and other autopilots share the stage. The switch is the
parameter FC_ENVELOPE (1 = on, the default; 0 = the setpoint goes to the Lee controller unfiltered).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flycam_sitl.adapters.mavlink.params import INT32, ParamSpec
from flycam_sitl.core.airframe import Airframe
from flycam_sitl.core.pos_arrays import M_ACTIVE, M_TRAJ, EnvelopeCommand, EnvelopeMemory, EnvelopeMode
from flycam_sitl.core.pos_control import pos_control_inplace
from flycam_sitl.core.pos_params import PARAM_NAMES, PosControlParams
from flycam_sitl.core.scurve import Limits, plan, track_limits
from flycam_sitl.core.setpoint import Setpoint
from flycam_sitl.core.state import VehicleState

SWITCH = "FC_ENVELOPE"
SWITCH_SPEC = ParamSpec(SWITCH, INT32, 1, 0, 1, "1: position-controlled modes go through PX4's envelope (0: off)")
Vec3 = tuple[float, float, float]
Axes = tuple[float | None, float | None, float | None]


@dataclass(frozen=True)
class WaypointLeg:
    """AC_WPNav S-curve legs (core/scurve.py): their limits, the time constant of their time scaler (s; 0 = none)
    and, for two legs, the fast waypoint ``via`` between them with the corner's limits (radius m, acceleration
    m/s^2)."""

    limits: Limits
    time_constant: float = 0.0
    via: Vec3 | None = None
    radius: float = 2.0
    accel_corner: float = 5.0


@dataclass(frozen=True)
class EnvelopeBinding:
    """An autopilot parameter feeding envelope parameters: envelope value = parameter value * scale."""

    field: str  # PosControlParams attribute (PX4 name)
    scale: float = 1.0
    also: tuple[str, ...] = ()  # further attributes fed the same value (ArduPilot's WPNAV_SPEED: cruise and limit)

    def __post_init__(self) -> None:
        for name in self.fields:
            if name not in PARAM_NAMES:
                raise ValueError(f"unknown envelope parameter {name!r}")

    @property
    def fields(self) -> tuple[str, ...]:
        return (self.field, *self.also)


class FleetEnvelope:
    """Envelope command, memory and parameters of B vehicles, plus each vehicle's on/off switch."""

    def __init__(self, batch: int, airframe: Airframe) -> None:
        self.command = EnvelopeCommand.create(batch)
        self.memory = EnvelopeMemory.create(batch)
        self.params = PosControlParams.for_airframe(airframe, batch)
        self.packed = self.params.packed()
        self.enabled = np.ones(batch, dtype=bool)
        self.extrapolate = np.zeros(batch, dtype=bool)  # OFFBOARD commands moved on between setpoints

    # ---------------------------------------------------------- commands
    def off(self, b: int) -> None:
        """Pass-through for vehicle b (its integrator and filters start afresh on the next activation)."""
        self.command.mode[b] = EnvelopeMode.OFF
        self.extrapolate[b] = False

    def offboard(self, b: int, pos: Axes, vel: Axes, acc: Vec3, extrapolate: bool = False) -> bool:
        """OFFBOARD position/velocity setpoint; ``extrapolate``: move it on with its velocity and acceleration
        between setpoints (FC_SP_PROPAGATE). False (and OFF) when the envelope is switched off for b."""
        if not self.enabled[b]:
            self.off(b)
            return False
        self.command.set_offboard(b, pos=pos, vel=vel, acc=acc)
        self.extrapolate[b] = extrapolate
        return True

    def auto(self, b: int, target: Vec3, speed_xy: float = math.nan, speed_up: float = math.nan,
             speed_dn: float = math.nan, ap_jerk: tuple[float, float] = (0.0, 0.0), leg: WaypointLeg | None = None,
             origin: Vec3 | None = None) -> bool:  # fmt: skip
        """AUTO trajectory to target (NED); NaN speeds = the AUTO defaults; ``ap_jerk`` > 0: ArduPilot's
        position-controller command model with these jerks (core/ap_shaper.py); ``leg``: ArduPilot's S-curve leg
        from ``origin`` (core/scurve.py), its time starting now. False (and OFF) when switched off."""
        if not self.enabled[b]:
            self.off(b)
            return False
        self.command.set_auto(b, target, speed_xy=speed_xy, speed_up=speed_up, speed_dn=speed_dn, ap_jerk=ap_jerk)
        if leg is not None and origin is not None:
            via = target if leg.via is None else leg.via
            deltas = np.array([np.subtract(via, origin), np.subtract(target, via)])
            lim = track_limits(deltas, leg.limits)
            profiles = plan(np.linalg.norm(deltas, axis=1), lim)
            if leg.via is None:
                profiles[1] = 0.0
            speeds = np.broadcast_to(np.asarray(lim.speed_xy, dtype=float), (2,))
            corner = (leg.radius, leg.accel_corner, float(np.max(leg.limits.accel_z)), float(speeds[0]),
                      float(speeds[1]))  # fmt: skip
            self.command.set_scurve(b, origin, via, profiles, leg.time_constant, corner)
            self.memory.start_scurve(b)
        self.extrapolate[b] = False
        return True

    def first_leg_done(self, b: int) -> bool:
        """Vehicle b's first S-curve leg is complete (AC_WPNav's s_finished): its time is over, or the second leg
        has run as long as the first had left when it started (half way through the corner); False if it flies
        none."""
        first, second = self.command.scurve[b], self.command.scurve_next[b]
        if self.command.mode[b] != EnvelopeMode.AUTO or (first[0] <= 0.0 and second[0] <= 0.0):
            return False
        left = max(first[0] - self.memory.scurve_time[b], 0.0)
        if second[0] <= 0.0:
            return bool(left <= 0.0)
        t2 = self.memory.scurve_next_time[b]
        return bool(t2 >= 0.0 and t2 >= left)

    def start_takeoff(self, b: int, ramp_s: float, spool_left_s: float, ceiling_z: float = math.nan) -> None:
        """Vehicle b's AUTO command (just written) is a takeoff: PX4's climb-speed ramp over ``ramp_s`` (>= 1 ms)
        after ``spool_left_s`` more seconds of motor spool-up (the vehicle kept on the ground); below ``ceiling_z``
        (NED: MPC_LAND_ALT1 above the ground) the climb's acceleration is the takeoff speed over ``ramp_s``."""
        ramp = max(float(ramp_s), 1e-3)
        self.command.takeoff_ramp[b] = ramp
        self.command.takeoff_ceiling[b] = float(ceiling_z)
        self.memory.takeoff_progress[b] = -max(float(spool_left_s), 0.0) / ramp

    def active(self, b: int) -> bool:
        return bool(self.command.mode[b] != EnvelopeMode.OFF)

    def arrived(self, idx: np.ndarray) -> np.ndarray:
        """Of vehicles idx, those flying AUTO whose trajectory reference sits on its target (snapped there)."""
        c, m = self.command.data[idx], self.memory.data[idx]
        auto = (c[:, 0] == EnvelopeMode.AUTO) & (m[:, M_ACTIVE] == EnvelopeMode.AUTO)
        return auto & np.all(m[:, M_TRAJ:M_TRAJ + 3] == c[:, 1:4], axis=1)  # type: ignore[no-any-return]

    # -------------------------------------------------------- parameters
    def bind(self, b: int, binding: EnvelopeBinding, value: float) -> str | None:
        """Write an autopilot parameter's value to every envelope parameter it feeds (all or none)."""
        old = [float(getattr(self.params, name)[b]) for name in binding.fields]
        for name in binding.fields:
            problem = self.set_param(b, name, value * binding.scale)
            if problem is not None:
                for name_back, value_back in zip(binding.fields, old, strict=True):
                    self.set_param(b, name_back, value_back)
                return problem
        return None

    def set_param(self, b: int, name: str, value: float) -> str | None:
        """Write one envelope parameter of vehicle b; an error text (value unchanged) if the set is unusable."""
        column = getattr(self.params, name)
        old = float(column[b])
        column[b] = value
        problems = self.params.validate()
        if problems:
            column[b] = old
            return "; ".join(problems)
        self.packed[b, PARAM_NAMES.index(name)] = value
        return None

    # --------------------------------------------------------- per frame
    def propagate(self, dt: float) -> None:
        """Extrapolate the OFFBOARD commands that ask for it: pos += vel dt + acc dt^2 / 2, vel += acc dt."""
        idx = np.flatnonzero(self.extrapolate)
        if idx.size == 0:
            return
        c = self.command
        vel, acc = c.vel[idx], c.acc[idx]
        c.pos[idx] = c.pos[idx] + vel * dt + 0.5 * acc * dt * dt  # NaN (unused) axes stay NaN
        c.vel[idx] = vel + acc * dt * c.vel_used[idx]

    def frame(self, state: VehicleState, setpoint: Setpoint, dt: float) -> None:
        """One envelope frame for the whole fleet, in place on the fleet setpoint."""
        pos_control_inplace(state, self.command, setpoint, self.packed, self.memory, dt, setpoint)
