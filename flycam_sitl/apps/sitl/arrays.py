"""Fleet-wide arrays shared by the fleet loop and the vehicles, and the row writers that turn a vehicle's intent
(idle, hold, ramp, offboard target) into core Setpoint rows and, where the autopilot controls position, into the
position-control envelope's command (apps/sitl/envelope.py; the envelope then rewrites those rows every frame).

Per-frame work on these arrays is vectorized over the fleet (ramp completion, yaw-rate integration); per-vehicle
Python only writes a row when a vehicle's intent changes (a mode change, a setpoint message).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flycam_sitl.adapters.mavlink.offboard import (
    KIND_ACCELERATION,
    KIND_ATTITUDE,
    KIND_POSITION,
    KIND_RATES,
    OffboardTarget,
)
from flycam_sitl.adapters.mavlink.offboard_batch import PositionTargets
from flycam_sitl.apps.sitl.envelope import FleetEnvelope, WaypointLeg
from flycam_sitl.apps.sitl.failures import GpsFault
from flycam_sitl.core import setpoint as spm
from flycam_sitl.core.airframe import P_FMAX, P_GRAVITY, P_MASS, P_SIZE, Airframe
from flycam_sitl.core.setpoint import Mode, Setpoint
from flycam_sitl.core.so3 import quat_to_R
from flycam_sitl.core.state import SL_R, SL_V, SL_X, VehicleState

#: PX4's braking delay in the Hold point: accel_delay_max / jerk = 0.6 MPC_JERK_AUTO / MPC_JERK_AUTO (navigator)
BRAKE_DELAY_S = 0.6


def yaw_of(R: np.ndarray) -> float:  # noqa: N803
    """Heading (rad) of a body-to-world rotation (3,3)."""
    return math.atan2(float(R[1, 0]), float(R[0, 0]))


class FleetArrays:
    def __init__(self, state: VehicleState, airframe: Airframe) -> None:
        B = state.batch
        self.state = state
        self.setpoint = Setpoint.zeros(B)
        self.params = np.broadcast_to(airframe.packed(), (B, P_SIZE)).copy()  # per-vehicle packed airframe
        self.ramp_target = np.zeros((B, 3))
        self.ramp_active = np.zeros(B, dtype=bool)
        self.yaw_ref = np.zeros(B)
        self.yaw_rate = np.zeros(B)
        self.yaw_rate_active = np.zeros(B, dtype=bool)
        self.prev_v = np.zeros((B, 3))
        self.envelope = FleetEnvelope(B, airframe)
        self.motor_health = np.ones((B, 4))  # per-rotor thrust factor, 0 = failed off (apps/sitl/failures.py)
        self.gps_faults: dict[int, GpsFault] = {}  # vehicles with an injected GPS failure
        self._intent: list[Callable[[], None] | None] = [None] * B  # the last row writer, replayed on a switch
        for b in range(B):
            self.idle(b, 0.0)

    # --------------------------------------------------------------- helpers
    def position(self, b: int) -> tuple[float, float, float]:
        x = self.state.data[b, SL_X]
        return (float(x[0]), float(x[1]), float(x[2]))

    def yaw(self, b: int) -> float:
        return yaw_of(self.state.data[b, SL_R].reshape(3, 3))

    def hover_thrust(self, b: int) -> float:
        return float(self.params[b, P_MASS] * self.params[b, P_GRAVITY])

    def max_thrust(self, b: int) -> float:
        return float(4.0 * self.params[b, P_FMAX])

    def _clear(self, b: int) -> np.ndarray:
        self.ramp_active[b] = False
        self.yaw_rate_active[b] = False
        self.yaw_rate[b] = 0.0
        row = self.setpoint.data[b]
        row[:] = 0.0
        row[spm.R_D] = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0)
        return row

    def _set_heading(self, row: np.ndarray, b: int, yaw: float) -> None:
        self.yaw_ref[b] = yaw
        row[spm.B1_D] = (math.cos(yaw), math.sin(yaw), 0.0)
        row[spm.B1_D_DOT] = 0.0
        row[spm.B1_D_DDOT] = 0.0

    def set_heading(self, b: int, yaw: float) -> None:
        """Change only the heading of vehicle b's current setpoint row (a slew step of an AUTO mode)."""
        self._set_heading(self.setpoint.data[b], b, yaw)

    # ----------------------------------------------------------------- rows
    def envelope_frame(self, frame_dt: float) -> None:
        """The envelope for every vehicle (OFF rows untouched), before the frame's physics."""
        self.envelope.propagate(frame_dt)
        self.envelope.frame(self.state, self.setpoint, frame_dt)

    def idle(self, b: int, thrust: float) -> None:
        """Rates mode, zero body rates, collective thrust (N): disarmed (0) or armed on the ground (idle)."""
        self.envelope.off(b)
        self._intent[b] = None
        row = self._clear(b)
        row[spm.MODE] = Mode.RATES
        row[spm.THRUST] = thrust
        self.yaw_ref[b] = self.yaw(b)

    def hold(self, b: int, x: tuple[float, float, float] | None = None, yaw: float | None = None) -> None:
        """Position hold at x (default: where the vehicle stops, as PX4's Hold) with heading yaw (default:
        current); through the envelope, an AUTO trajectory to x."""
        row = self._clear(b)
        row[spm.MODE] = Mode.POSITION
        here = self.hold_point(b) if x is None else x
        heading = self.yaw(b) if yaw is None else yaw
        row[spm.X_D] = here
        self._set_heading(row, b, heading)
        self.envelope.auto(b, here)
        self._intent[b] = lambda: self.hold(b, here, heading)

    def hold_point(self, b: int) -> tuple[float, float, float]:
        """Where vehicle b is to hold, as PX4's Hold in flight (Navigator's preproject_stop_point): ahead along its
        course over ground by PX4's braking distance v (v / 2 MPC_ACC_HOR + 0.6 s), at its current altitude; where
        it is without the envelope (the Lee controller brakes at once)."""
        x, v = self.state.x[b], self.state.v[b]
        here = (float(x[0]), float(x[1]), float(x[2]))
        speed = math.hypot(float(v[0]), float(v[1]))
        if not self.envelope.enabled[b] or speed < 1e-6:
            return here
        acc = float(self.envelope.params.MPC_ACC_HOR[b])
        ahead = speed / (2.0 * acc) + BRAKE_DELAY_S  # braking distance per m/s of speed
        return (here[0] + float(v[0]) * ahead, here[1] + float(v[1]) * ahead, here[2])

    def ramp(
        self,
        b: int,
        start: tuple[float, float, float],
        target: tuple[float, float, float],
        speed: float,
        yaw: float | None = None,
        ap_jerk: tuple[float, float] = (0.0, 0.0),
        leg: WaypointLeg | None = None,
    ) -> None:
        """Move the position reference from start to target at constant speed (core propagation), then stop.

        Through the envelope: an AUTO trajectory from where the vehicle (or its current AUTO reference) is, with
        ``speed`` as the horizontal speed, or as the climb/descent speed of a vertical move; done (``finish_ramps``)
        when the reference settles on the target. ``ap_jerk`` > 0: ArduPilot's position-controller command model
        (core/ap_shaper.py) instead of PX4's AUTO smoothing; ``leg``: ArduPilot's S-curve leg from ``start``
        (core/scurve.py), done at the end of its time."""
        row = self._clear(b)
        row[spm.MODE] = Mode.POSITION
        d = np.subtract(target, start)
        n = float(np.linalg.norm(d))
        row[spm.X_D] = start
        heading = self.yaw(b) if yaw is None else yaw
        self._set_heading(row, b, heading)
        self._intent[b] = lambda: self._resume_ramp(b, target, speed, heading, ap_jerk, leg)
        vertical = math.hypot(float(d[0]), float(d[1])) < 1e-3
        lim = self.envelope.params  # a vertical move at its own speed, within the vertical limits
        up, dn = (min(speed, float(lim.MPC_Z_VEL_MAX_UP[b])), min(speed, float(lim.MPC_Z_VEL_MAX_DN[b]))) \
            if vertical else (math.nan, math.nan)
        if self.envelope.auto(b, target, math.nan if vertical else speed, up, dn, ap_jerk, leg, start):
            self.ramp_target[b] = target
            self.ramp_active[b] = n >= 1e-6
            return
        if n < 1e-6:
            row[spm.X_D] = target
            return
        row[spm.V_D] = d / n * speed
        row[spm.PROPAGATE] = 1.0
        self.ramp_target[b] = target
        self.ramp_active[b] = True

    def _resume_ramp(self, b: int, target: tuple[float, float, float], speed: float, yaw: float,
                     ap_jerk: tuple[float, float] = (0.0, 0.0), leg: WaypointLeg | None = None) -> None:  # fmt: skip
        if self.ramp_active[b]:
            self.ramp(b, self.position(b), target, speed, yaw, ap_jerk, leg)
        else:
            self.hold(b, target, yaw)

    def set_envelope(self, b: int, on: bool) -> None:
        """Switch vehicle b's envelope on or off (FC_ENVELOPE), rewriting its current intent either way."""
        if bool(self.envelope.enabled[b]) == on:
            return
        self.envelope.enabled[b] = on
        replay = self._intent[b]
        if replay is not None:
            replay()

    def _offboard_envelope(self, b: int, t: OffboardTarget, propagate: bool) -> None:
        """Position/velocity offboard targets go through the envelope (acceleration-only ones do not)."""
        if t.kind in (KIND_ATTITUDE, KIND_RATES) or (t.kind == KIND_ACCELERATION and not t.has_velocity):
            self.envelope.off(b)
            return
        pu, p = t.pos_used, t.position
        pos = (p[0] if pu[0] else None, p[1] if pu[1] else None, p[2] if pu[2] else None)
        vel: tuple[float | None, float | None, float | None] = t.velocity if t.has_velocity else (None, None, None)
        moving = t.has_velocity or t.has_acceleration
        self.envelope.offboard(b, pos, vel, t.acceleration, moving and (t.kind != KIND_POSITION or propagate))

    def offboard(self, b: int, t: OffboardTarget, propagate_position: bool) -> None:
        """Write a validated offboard target as vehicle b's setpoint row (one row assignment: the hot path)."""
        self._offboard_envelope(b, t, propagate_position)
        self._intent[b] = lambda: self.offboard(b, t, propagate_position)
        self.ramp_active[b] = False
        self.yaw_rate_active[b] = False
        self.yaw_rate[b] = 0.0
        v = [0.0] * spm.SETPOINT_SIZE
        v[spm.R_D.start] = v[spm.R_D.start + 4] = v[spm.R_D.start + 8] = 1.0
        if t.kind in (KIND_ATTITUDE, KIND_RATES):
            v[spm.MODE] = float(Mode.ATTITUDE if t.kind == KIND_ATTITUDE else Mode.RATES)
            if t.kind == KIND_ATTITUDE:
                v[spm.R_D] = quat_to_R(np.asarray(t.quaternion)).reshape(9).tolist()
            v[spm.OMEGA_D] = t.body_rates
            v[spm.THRUST] = t.thrust * self.max_thrust(b)
            self.setpoint.data[b] = v
            self.yaw_ref[b] = self.yaw(b)
            return
        cur_x = self.state.data[b, SL_X].tolist()
        pu = t.pos_used
        v[spm.MODE] = float(Mode.POSITION)
        v[spm.X_D] = [t.position[i] if pu[i] else cur_x[i] for i in range(3)]
        if t.kind == KIND_ACCELERATION and not t.has_velocity:
            v[spm.V_D] = self.state.data[b, SL_V].tolist()
        else:
            v[spm.V_D] = t.velocity
        v[spm.A_D] = t.acceleration
        moving = t.has_velocity or t.has_acceleration
        if moving and (t.kind != KIND_POSITION or propagate_position):
            v[spm.PROPAGATE] = 1.0
        if t.yaw is not None:
            yaw = t.yaw
            rate = t.yaw_rate if t.yaw_rate is not None else 0.0
        else:
            yaw = float(self.yaw_ref[b])
            rate = t.yaw_rate if t.yaw_rate is not None else 0.0
            if rate != 0.0:
                self.yaw_rate[b] = rate
                self.yaw_rate_active[b] = True
        c, s_ = math.cos(yaw), math.sin(yaw)
        v[spm.B1_D] = (c, s_, 0.0)
        v[spm.B1_D_DOT] = (-s_ * rate, c * rate, 0.0)
        self.yaw_ref[b] = yaw
        self.setpoint.data[b] = v

    def replay_offboard(self, b: int, targets: PositionTargets, row: int, propagate_position: bool) -> None:
        """Vehicle b's intent is row ``row`` of a batch of targets (apps/sitl/offboard_rows.py wrote it)."""
        self._intent[b] = lambda: self.offboard(b, targets.target(row), propagate_position)

    def manual(self, b: int, t: OffboardTarget, free_xy: bool) -> None:
        """A stick-mode command (PX4 POSCTL / ALTCTL): written as an offboard target; ``free_xy``: no horizontal
        velocity loop in the envelope, the target's acceleration alone (ALTCTL's tilt)."""
        self.offboard(b, t, False)
        if free_xy and self.envelope.active(b):
            self.envelope.command.free[b, :2] = 1.0
        self._intent[b] = lambda: self.manual(b, t, free_xy)

    # ------------------------------------------------------- per-frame, vectorized
    def integrate_yaw(self, frame_dt: float) -> None:
        idx = np.flatnonzero(self.yaw_rate_active)
        if idx.size == 0:
            return
        rate = self.yaw_rate[idx]
        psi = np.remainder(self.yaw_ref[idx] + rate * frame_dt + np.pi, 2 * np.pi) - np.pi
        self.yaw_ref[idx] = psi
        c, s = np.cos(psi), np.sin(psi)
        d = self.setpoint.data
        d[idx, spm.B1_D.start] = c
        d[idx, spm.B1_D.start + 1] = s
        d[idx, spm.B1_D.start + 2] = 0.0
        d[idx, spm.B1_D_DOT.start] = -s * rate
        d[idx, spm.B1_D_DOT.start + 1] = c * rate
        d[idx, spm.B1_D_DOT.start + 2] = 0.0

    def finish_ramps(self) -> list[int]:
        """Clamp every ramp whose reference reached (or passed) its target; returns those vehicles (with the
        envelope: every AUTO trajectory that settled on its target)."""
        idx = np.flatnonzero(self.ramp_active)
        if idx.size == 0:
            return []
        on = self.envelope.command.mode[idx] != 0
        if on.any():
            arrived = idx[on][self.envelope.arrived(idx[on])]
            self.ramp_active[arrived] = False
            return arrived.tolist() + self._finish_plain_ramps(idx[~on])  # type: ignore[no-any-return]
        return self._finish_plain_ramps(idx)

    def _finish_plain_ramps(self, idx: np.ndarray) -> list[int]:
        if idx.size == 0:
            return []
        d = self.setpoint.data
        rem = self.ramp_target[idx] - d[idx, spm.X_D]
        done = np.einsum("ij,ij->i", rem, d[idx, spm.V_D]) <= 0.0
        if not done.any():
            return []
        fin = idx[done]
        d[fin, spm.X_D] = self.ramp_target[fin]
        d[fin, spm.V_D] = 0.0
        d[fin, spm.A_D] = 0.0
        d[fin, spm.PROPAGATE] = 0.0
        self.ramp_active[fin] = False
        return fin.tolist()  # type: ignore[no-any-return]
