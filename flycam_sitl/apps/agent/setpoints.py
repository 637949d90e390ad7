"""The agent's setpoints: hold where the vehicle is, or one formation-law step (eq. 1-10) sent over MAVLink."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.adapters.mavlink.client import control
from flycam_sitl.adapters.mavlink.client.link import VehicleLink
from flycam_sitl.adapters.zenoh_bus import codec
from flycam_sitl.adapters.zenoh_bus.neighbours import NeighbourTable
from flycam_sitl.apps.agent.sensing import MotionEstimate, StampAge, ahead, relative_neighbours, state_arrays, target_at
from flycam_sitl.core.accel_lead import lead_acceleration
from flycam_sitl.core.formation import FormationCommand, formation_command, goal_kinematics_one
from flycam_sitl.core.formation_batch import LawInput
from flycam_sitl.core.target import TargetState

#: s of vehicle time from the setpoint's arrival to its use: the autopilot's next position-control cycle (the SITL's
#: 100 Hz frame; PX4's mc_pos_control runs with the estimator, 50-250 Hz)
EFFECT_S = 0.01
MAX_LEAD_S = 0.25  # s: the look-ahead never exceeds this (a starved agent does not extrapolate further)
RAMP_DONE_S = 1e3  # s: a hold's goal at rest is given a t0 this long ago (the eq. 8 ramp at 1)


class Setpoints:
    """SET_POSITION_TARGET_LOCAL_NED for one agent. ``origin``: mission-frame position of the vehicle's LOCAL_NED
    origin; ``setpoint_kind`` "va" (velocity + acceleration + yaw) or "pva" (plus position); ``accel_lead_s``: see
    docs/agent.md; ``compensate_latency``: evaluate the law at the instant the setpoint takes effect (docs/agent.md,
    "Latency compensation")."""

    def __init__(self, mission: Mission, agent_id: int, rng: np.random.Generator, setpoint_kind: str = "va",
                 accel_lead_s: float = 0.0, compensate_latency: bool = True) -> None:  # fmt: skip
        self.mission = mission
        self.law = mission.law
        self.offset = mission.formation.offsets()[agent_id : agent_id + 1]  # (1, 3)
        self.rng = rng
        self.setpoint_kind = setpoint_kind
        self.accel_lead_s = accel_lead_s
        self.origin = np.zeros(3)
        self.hold_x: np.ndarray | None = None
        self.hold_yaw = 0.0
        self._a_prev: tuple[float, np.ndarray] | None = None
        self.compensate_latency = compensate_latency
        self.motion = MotionEstimate()  # the neighbours', by agent id
        self.own_motion = MotionEstimate()  # the own vehicle's (key 0)
        self.stamp_age = StampAge()
        self.lead_s = 0.0  #: the last law step's look-ahead (s of vehicle time)
        self.lead_sum_s = 0.0  # and their sum over ``lead_count`` law steps (the mean, for the status lines)
        self.lead_count = 0
        #: the law's evaluation; None: this agent's own call (a multi-agent host sets its batched one, host_batch.py)
        self.evaluate: Callable[[LawInput], FormationCommand] | None = None

    def hold_at_altitude(self, link: VehicleLink, altitude_m: float) -> None:
        """Make the next holds keep the current horizontal position and yaw at ``altitude_m`` above home (what PX4's
        Hold after a take-off does: the vehicle may still be climbing or wandering when the take-off completes)."""
        home_z = float(link.tm.home_local[2]) if link.tm.home_local is not None else 0.0
        self.hold_x = np.array([link.tm.x[0], link.tm.x[1], home_z - altitude_m])
        self.hold_yaw = link.tm.yaw

    def hold(self, link: VehicleLink, avoid: NeighbourTable | None = None) -> bool:
        """Hold the position (and yaw) of the first call since the last formation setpoint (or the one of
        :meth:`hold_at_altitude`); with ``avoid``, still avoiding those neighbours (:meth:`_avoiding`). True when
        the setpoint avoided."""
        if self.hold_x is None:
            self.hold_x = link.tm.x.copy()
            self.hold_yaw = link.tm.yaw
        if avoid is not None and self._avoiding(link, avoid):
            return True
        control.send_setpoint(link, link.tm.t, self.hold_x, np.zeros(3), np.zeros(3), self.hold_yaw)
        return False

    def lead(self, link: VehicleLink) -> float:
        """Vehicle seconds from the newest telemetry stamp to the instant a setpoint sent now takes effect: the
        stamp's age on the vehicle clock (:class:`sensing.StampAge` over the link's clock readings, clock.py), plus
        EFFECT_S, at most MAX_LEAD_S; 0 when not compensating."""
        c = link.clock
        if not self.compensate_latency or not c.valid:
            return 0.0
        age = self.stamp_age.age(link.tm.t, c.continued(c.last_stamp), c.last_wall, c.rate, time.monotonic())
        return min(age + EFFECT_S, MAX_LEAD_S)

    def law_input(self, link: VehicleLink, table: NeighbourTable, target: codec.TargetState) -> LawInput:
        """What the law needs (own state, sensed neighbours, target, goal) at the instant the setpoint takes effect:
        the newest telemetry instant moved on by :meth:`lead`, every input extrapolated to it with its velocity and
        its finite-difference acceleration (compensating the age of the own and the neighbours' states)."""
        return self._input(link, table, lambda t: (target_at(target, t), self.offset, target.t0))

    def _input(self, link: VehicleLink, table: NeighbourTable,
               goal: Callable[[float], tuple[TargetState, np.ndarray, float]]) -> LawInput:  # fmt: skip
        """:meth:`law_input` for ``goal(t)`` = (target state at t, formation offset, the ramp's t0)."""
        tm = link.tm
        t = tm.t
        others = table.obstacles(now_sim=t)  # neighbours and traffic (vehicles whose agent is gone)
        h = self.lead(link)
        x, v = tm.x + self.origin, tm.v
        accel = None
        arrays = state_arrays(others)
        if self.compensate_latency:
            x, v = ahead(x, v, self.own_motion.update(0, t, tm.v), h)
            ids = [s.agent_id for s in others]
            accel = self.motion.update_many(ids, arrays[0], arrays[2])
            self.motion.forget(set(ids))
            self.lead_s = h
            self.lead_sum_s += h
            self.lead_count += 1
        nb = relative_neighbours(t + h, x, v, others, self.law.rho, self.mission.sensing.range_noise_m, self.rng,
                                 accel, arrays)  # fmt: skip
        ts, offset, t0 = goal(t + h)
        goals, heading = goal_kinematics_one(ts, offset)
        return LawInput(t + h, t0, x[None, None], v[None, None], tm.R[None, None], goals, nb, heading)

    def _avoiding(self, link: VehicleLink, table: NeighbourTable) -> bool:
        """The hold that still avoids (the target is lost in FORMATION): the law with the hold point as a goal at
        rest gives the neighbour part of the velocity (eq. 5 and the closing-speed brake, which the law never
        ramps). Zero (no neighbour inside L_r, none closing too fast): False, the plain hold goes out; otherwise the
        law's step (towards the hold point, away from the neighbours) is sent at the hold's heading: True."""
        assert self.hold_x is not None
        rest = TargetState.from_arrays(self.hold_x + self.origin, np.zeros(3), np.zeros(3), self.hold_yaw, 0.0, 0.0)
        inp = self._input(link, table, lambda t: (rest, np.zeros((1, 3)), t - RAMP_DONE_S))
        cmd = formation_command(inp.t, inp.x, inp.v, inp.R, inp.goals, inp.neighbours, inp.target_heading,
                                self.law, t0=inp.t0)  # fmt: skip
        if not np.any(cmd.v_rep):
            return False
        control.send_setpoint(link, link.tm.t, None, cmd.v_d[0, 0], cmd.a_d[0, 0], self.hold_yaw)
        return True

    def formation(self, link: VehicleLink, table: NeighbourTable, target: codec.TargetState) -> None:
        """One law step at the newest telemetry instant (through :attr:`evaluate`: a host batches its agents)."""
        inp = self.law_input(link, table, target)
        if self.evaluate is None:
            cmd = formation_command(inp.t, inp.x, inp.v, inp.R, inp.goals, inp.neighbours, inp.target_heading,
                                    self.law, t0=inp.t0)  # fmt: skip
        else:
            cmd = self.evaluate(inp)
        self.send(link, link.tm.t, cmd)

    def send(self, link: VehicleLink, t: float, cmd: FormationCommand) -> None:
        """The law's command as SET_POSITION_TARGET_LOCAL_NED."""
        # "va" (default): velocity + acceleration only; the autopilot anchors the reference at its own position when
        # the setpoint arrives (x_d = x_i of eq. 9 at the freshest instant), so link latency cannot bias the position.
        # "pva": also the position x_d = x_i measured at the telemetry time stamp.
        x_d = cmd.x_d[0, 0] - self.origin if self.setpoint_kind == "pva" else None
        b1, b1_dot = cmd.b1_d[0, 0], cmd.b1_d_dot[0, 0]
        yaw = math.atan2(b1[1], b1[0])
        yaw_rate = float(b1[0] * b1_dot[1] - b1[1] * b1_dot[0])
        a_d = cmd.a_d[0, 0]
        a_sent = a_d
        if self._a_prev is not None:
            # MAVLink carries no jerk: lead the acceleration by the attitude loop's lag instead (docs/agent.md)
            a_sent = lead_acceleration(a_d, self._a_prev[1], t - self._a_prev[0], self.accel_lead_s)
        self._a_prev = (t, a_d.copy())
        control.send_setpoint(link, t, x_d, cmd.v_d[0, 0], a_sent, yaw, yaw_rate)
        self.hold_x = None
