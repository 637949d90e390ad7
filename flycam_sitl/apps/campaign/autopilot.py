"""The campaign through an autopilot: the law's setpoints fed the way an agent feeds them, through the envelope the
SITL flies (``flycam-sitl campaign --autopilot px4|ardupilot``; docs/reproduction.md, "On PX4 and ArduCopter").

``lee`` (the default, the paper) hands the law's full reference (x_d, v_d, a_d, j_d, b1_d and derivatives) to the
Lee controller once per law step. ``px4`` and ``ardupilot`` do what `fly` does instead, batched over every camera
of every run:

- per law step (1/dk) the agent's SET_POSITION_TARGET_LOCAL_NED (apps/agent/setpoints.py): velocity v_d, the
  acceleration a_d led by ``accel_lead_s`` of its finite-difference jerk (core/accel_lead.py), yaw and yaw rate;
  with ``setpoint = "pva"`` also the position x_d (the camera's position: eq. 9's x_d = x_i);
- written as the SITL writes an accepted offboard target (apps/sitl/offboard_rows.py): the envelope command
  (OFFBOARD, velocity used, position only for "pva", extrapolated between setpoints as FC_SP_PROPAGATE does) and
  the Lee row's heading (b1_d from the yaw, b1_d_dot from the yaw rate);
- per fleet frame (``frame_steps`` physics steps, 100 Hz at 500 Hz physics) the fleet's order: the command moved on
  (``FleetEnvelope.propagate``), the envelope (``FleetEnvelope.frame``: core/pos_control.py), the physics
  (core/sim.py) - the same objects and kernels the SITL fleet runs;
- parameters as a vehicle of that autopilot has them when the agent starts flying: the personality's parameter
  table at its defaults mapped onto the envelope (``Personality.envelope_map``: PX4's MPC_*, ArduCopter's WPNAV_*,
  ANGLE_MAX, PSC_*) with the mission's PARAM_SETs for that autopilot (``[autopilot_params]`` for PX4,
  ``[ardupilot_params]`` for ArduCopter; a value outside the parameter's range is refused as the SITL refuses it).

What differs from `fly`: no link latency (the agent sees the state of the instant it sends, and the setpoint is used
from the next frame on), float64 setpoints (MAVLink carries float32), the cameras start hovering at their initial
points (fly climbs there from the ground) and neighbours are sensed from the true states.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.adapters.config.agents import SetpointKind
from flycam_sitl.adapters.config.mission import Mission
from flycam_sitl.apps.sitl.config import FleetConfig
from flycam_sitl.apps.sitl.envelope import FleetEnvelope
from flycam_sitl.apps.sitl.personality import PERSONALITIES
from flycam_sitl.core import pos_arrays as pa
from flycam_sitl.core import setpoint as spm
from flycam_sitl.core.accel_lead import lead_acceleration
from flycam_sitl.core.airframe import Airframe
from flycam_sitl.core.formation import FormationCommand
from flycam_sitl.core.pos_params import PosControlParams
from flycam_sitl.core.setpoint import Mode, Setpoint
from flycam_sitl.core.sim import advance_inplace
from flycam_sitl.core.state import VehicleState

F64 = NDArray[np.float64]

#: physics steps per fleet frame, as the SITL fleet runs them (FleetConfig.frame_steps' default)
FRAME_STEPS: int = next(f.default for f in fields(FleetConfig) if f.name == "frame_steps")  # type: ignore[assignment]
#: the acceleration lead `fly` gives its agents (fly --accel-lead's default)
FLY_ACCEL_LEAD_S = 0.2


class Autopilot(StrEnum):
    LEE = "lee"  # the paper: the law's reference straight into the Lee controller
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


@dataclass(frozen=True)
class Feeding:
    """How the campaign's agents feed the autopilot (``lee``: no autopilot, the fields are unused)."""

    autopilot: Autopilot = Autopilot.LEE
    setpoint: SetpointKind = SetpointKind.VA
    accel_lead_s: float = FLY_ACCEL_LEAD_S
    #: FC_SP_PROPAGATE: a position + velocity ("pva") setpoint is extrapolated between setpoints (velocity-only
    #: setpoints always are)
    propagate: bool = True


def envelope_overrides(autopilot: Autopilot, mission: Mission, airframe: Airframe) -> dict[str, float]:
    """The envelope parameters (PX4 names) a vehicle of ``autopilot`` flies the mission with: its parameter table's
    defaults with the mission's PARAM_SETs for it ([autopilot_params] for PX4, [ardupilot_params] for ArduCopter;
    a value outside the parameter's range is refused, as the SITL refuses it) through its envelope map."""
    personality = PERSONALITIES[autopilot.value]
    specs = {s.name: s for s in personality.param_specs(airframe)}
    values = {name: float(s.default) for name, s in specs.items()}
    # apps/agent/connect.py: [autopilot_params] go to PX4 vehicles, [ardupilot_params] to ArduCopter ones
    sets = mission.autopilot_params if autopilot is Autopilot.PX4 else mission.ardupilot_params
    for name, value in sets:
        s = specs.get(name)
        if s is not None and s.minimum <= value <= s.maximum:
            values[name] = float(value)
    out: dict[str, float] = {}
    for name, binding in personality.envelope_map.items():
        if name in values:
            for f in binding.fields:
                out[f] = values[name] * binding.scale
    return out


def frames_per_law_step(mission: Mission) -> int:
    """Fleet frames in one law step; the law's dk must be a whole number of frames."""
    frames, rest = divmod(mission.substeps, FRAME_STEPS)
    if rest or frames < 1:
        raise ValueError(
            f"{mission.path}: mission.physics_rate_hz x law.dk_s = {mission.substeps} physics steps per "
            f"law step, not a whole number of the SITL's {FRAME_STEPS}-step frames"
        )
    return frames


class EnvelopeFeed:
    """The agents' setpoints of a batch of B cameras through the autopilot's envelope (one ``FleetEnvelope``)."""

    def __init__(self, feeding: Feeding, mission: Mission, airframe: Airframe, batch: int) -> None:
        if feeding.autopilot is Autopilot.LEE:
            raise ValueError("the lee campaign has no envelope")
        self.feeding = feeding
        self.frames = frames_per_law_step(mission)
        self.frame_dt = FRAME_STEPS * mission.dt
        self.dt = mission.dt
        self.env = FleetEnvelope(batch, airframe)
        params = PosControlParams.for_airframe(
            airframe, batch, **envelope_overrides(feeding.autopilot, mission, airframe)
        )
        self.env.params = params
        self.env.packed = params.packed()
        self._a_prev: F64 | None = None
        self._t_prev = 0.0

    def send(self, t: float, cmd: FormationCommand, state: VehicleState, sp: Setpoint) -> None:
        """The law's step at t as the agents send it and the SITL writes it (envelope command and Lee row)."""
        v_d = cmd.v_d.reshape(-1, 3)
        a_d = cmd.a_d.reshape(-1, 3)
        a_sent = (
            a_d
            if self._a_prev is None
            else lead_acceleration(a_d, self._a_prev, t - self._t_prev, self.feeding.accel_lead_s)
        )
        self._a_prev, self._t_prev = a_d.copy(), t
        b1 = cmd.b1_d.reshape(-1, 3)
        b1_dot = cmd.b1_d_dot.reshape(-1, 3)
        yaw = np.arctan2(b1[:, 1], b1[:, 0])
        rate = b1[:, 0] * b1_dot[:, 1] - b1[:, 1] * b1_dot[:, 0]
        pva = self.feeding.setpoint is SetpointKind.PVA
        c = self.env.command.data
        c[:, pa.C_FREE] = 0.0
        c[:, pa.C_MODE] = pa.EnvelopeMode.OFFBOARD
        c[:, pa.C_POS] = cmd.x_d.reshape(-1, 3) if pva else np.nan
        c[:, pa.C_VEL] = v_d
        c[:, pa.C_POS_USED] = 1.0 if pva else 0.0
        c[:, pa.C_VEL_USED] = 1.0
        c[:, pa.C_ACC] = a_sent
        self.env.extrapolate[:] = (not pva) or self.feeding.propagate  # a moving velocity target always moves on
        row = sp.data
        row[:] = 0.0
        row[:, spm.R_D.start] = row[:, spm.R_D.start + 4] = row[:, spm.R_D.start + 8] = 1.0
        row[:, spm.MODE] = float(Mode.POSITION)
        row[:, spm.X_D] = cmd.x_d.reshape(-1, 3) if pva else state.x
        row[:, spm.V_D] = v_d
        row[:, spm.A_D] = a_sent
        row[:, spm.PROPAGATE] = 1.0 if (not pva) or self.feeding.propagate else 0.0
        cy, sy = np.cos(yaw), np.sin(yaw)
        row[:, spm.B1_D.start] = cy
        row[:, spm.B1_D.start + 1] = sy
        row[:, spm.B1_D_DOT.start] = -sy * rate
        row[:, spm.B1_D_DOT.start + 1] = cy * rate

    def fly(self, state: VehicleState, sp: Setpoint, airframe: F64, parallel: bool | None, cmd_buf: F64,
            wr_buf: F64, sat_buf: NDArray[np.bool_], saturated: NDArray[np.bool_]) -> None:  # fmt: skip
        """One law step of fleet frames: command moved on, envelope, physics (``saturated`` |= clipped rotors)."""
        saturated[:] = False
        for _ in range(self.frames):
            self.env.propagate(self.frame_dt)
            self.env.frame(state, sp, self.frame_dt)
            advance_inplace(state, sp, airframe, self.dt, FRAME_STEPS, True, parallel, cmd_buf, wr_buf, sat_buf)
            saturated |= sat_buf
