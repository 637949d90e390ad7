"""PX4's multicopter land detector (land_detector/MulticopterLandDetector) as the PX4 personality runs it: when the
vehicle counts as landed after it touched the ground, which EXTENDED_SYS_STATE's ON_GROUND and the auto-disarm
(COM_DISARM_LAND after landed) follow.

PX4 goes through three stages, each a hysteresis of LNDMC_TRIG_TIME / 3 on its conditions: ground contact (no
vertical or horizontal movement, a descent commanded and the thrust low: below MPC_THR_MIN + 30 % of the range up to
MPC_THR_HOVER), maybe landed (the thrust at its minimum, which mc_pos_control commands once ground contact is seen),
landed. The low-thrust condition is what takes time after the touchdown: the vertical velocity loop, still asked to
descend at MPC_LAND_SPEED, lowers the thrust by MPC_Z_VEL_P_ACC x the speed error at once and its integrator by
MPC_Z_VEL_I_ACC x the error per second. The SITL models that wait from those parameters (``low_thrust_s``) and the
stages from LNDMC_TRIG_TIME; it runs no hover-thrust estimator, so the 30 % threshold applies (PX4 relaxes it to 60 %
with a valid estimate; the recorded SIH landings took 2.2 and 2.3-3.3 s from the touchdown to ON_GROUND, which the
30 % threshold reproduces: 2.9 s with the default airframe). Leaving the ground ends the landed state at once
(PX4: no hysteresis that way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from flycam_sitl.adapters.mavlink.params import REAL32, ParamSpec
from flycam_sitl.core.airframe import GRAVITY

LOW_THRUST_SHARE = 0.3  # of MPC_THR_MIN..MPC_THR_HOVER: ground contact needs the thrust below it


class Params(Protocol):
    """The parameter table (apps/sitl/parameters.py ParamTable) or any name -> value mapping."""

    def __getitem__(self, name: str) -> float: ...


LAND_DETECTOR_PARAMS = [
    ParamSpec(
        "LNDMC_TRIG_TIME",
        REAL32,
        1.0,
        0.1,
        10.0,
        "land detector trigger time (s): the three stages "
        "(ground contact, maybe landed, landed) take a third each once their conditions hold",
    ),
]


def low_thrust_s(params: Params) -> float:
    """Seconds after the touchdown until the vertical velocity loop has brought the thrust below the ground-contact
    threshold, the descent speed error being MPC_LAND_SPEED (the vehicle stopped, the setpoint still descending)."""
    hover, low = params["MPC_THR_HOVER"], params["MPC_THR_MIN"]
    threshold = low + LOW_THRUST_SHARE * (hover - low)
    error = params["MPC_LAND_SPEED"]
    needed = GRAVITY * (1.0 - threshold / hover)  # m/s^2 of downward demand that bring the thrust there
    p_gain, i_gain = params["MPC_Z_VEL_P_ACC"], params["MPC_Z_VEL_I_ACC"]
    if needed <= p_gain * error:
        return 0.0
    return (needed - p_gain * error) / (i_gain * error)


def landed_delay_s(params: Params) -> float:
    """Seconds from the touchdown to PX4's landed (ON_GROUND): the low-thrust wait, then the three stages."""
    return low_thrust_s(params) + params["LNDMC_TRIG_TIME"]


@dataclass
class LandDetector:
    """One vehicle's land detector, updated by the personality's 10 Hz tick while armed."""

    contact_at: float = math.inf  # sim time of the touchdown (inf: in the air)
    landed_at: float = -math.inf  # sim time PX4 counts it landed (-inf: on the ground since arming; inf: not yet)
    auto_landing: bool = False  # the touchdown ended an AUTO landing (Land, RTL, a mission's land): LANDING till landed

    def reset(self, on_ground: bool) -> None:
        """Arming (and disarmed): landed where the vehicle sits on the ground."""
        self.contact_at = -math.inf if on_ground else math.inf
        self.landed_at = -math.inf if on_ground else math.inf
        self.auto_landing = False

    def update(self, t: float, contact: bool, params: Params) -> bool:
        """Advance to sim time ``t`` with ground ``contact`` or not; True on the tick the vehicle becomes landed."""
        if not contact:
            self.reset(False)
            return False
        if self.contact_at == math.inf:
            self.contact_at = t
        if self.landed_at != math.inf:
            return False
        due = self.contact_at + landed_delay_s(params)
        if t + 1e-9 >= due:
            self.landed_at = due
            self.auto_landing = False
            return True
        return False

    @property
    def landed(self) -> bool:
        return self.landed_at != math.inf

    @property
    def touching_down(self) -> bool:
        """On the ground, not yet landed for PX4."""
        return self.contact_at != math.inf and not self.landed
