"""Many accepted LOCAL_NED offboard targets written as setpoint rows at once: ``FleetArrays.offboard`` as columns.

:func:`write_offboard_rows` gives every vehicle of ``idx`` (each at most once) the setpoint row, envelope command,
heading reference, yaw-rate integration and replayable intent that ``FleetArrays.offboard(b, target, propagate)``
gives it for the same target, bit for bit (tests/mavlink/test_inbound_batched.py flies both side by side). Headings
are computed with ``math.cos``/``math.sin`` per row, as the one-row writer does, so that no libm/SIMD difference
creeps in.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from flycam_sitl.adapters.mavlink.offboard import KIND_ACCELERATION, KIND_POSITION
from flycam_sitl.adapters.mavlink.offboard_batch import PositionTargets
from flycam_sitl.core import pos_arrays as pa
from flycam_sitl.core import setpoint as spm
from flycam_sitl.core.setpoint import Mode
from flycam_sitl.core.state import SL_V, SL_X

if TYPE_CHECKING:
    from flycam_sitl.apps.sitl.arrays import FleetArrays


def _envelope(a: FleetArrays, b: np.ndarray, t: PositionTargets, rows: np.ndarray, moving: np.ndarray,
              extrapolate: np.ndarray) -> None:  # fmt: skip
    """FleetArrays._offboard_envelope for the rows: OFF (acceleration only, or envelope switched off) or OFFBOARD."""
    env = a.envelope
    kind_acc = np.array([k == KIND_ACCELERATION for k in t.kind], dtype=bool)[rows]
    on = env.enabled[b] & ~(kind_acc & ~t.has_velocity[rows])
    off = b[~on]
    env.command.data[off, pa.C_MODE] = pa.EnvelopeMode.OFF
    env.extrapolate[off] = False
    bo, ro = b[on], rows[on]
    c = env.command.data
    c[bo, pa.C_FREE] = 0.0
    c[bo, pa.C_MODE] = pa.EnvelopeMode.OFFBOARD
    pu = t.pos_used[ro]
    c[bo, pa.C_POS] = np.where(pu, t.position[ro], math.nan)
    hv = t.has_velocity[ro]
    c[bo, pa.C_VEL] = np.where(hv[:, None], t.velocity[ro], 0.0)
    c[bo, pa.C_POS_USED] = pu
    c[bo, pa.C_VEL_USED] = np.repeat(hv[:, None], 3, axis=1)
    c[bo, pa.C_ACC] = t.acceleration[ro]
    env.extrapolate[bo] = (moving & extrapolate)[on]


def write_offboard_rows(a: FleetArrays, idx: list[int], t: PositionTargets, rows: list[int],
                        propagate: list[bool]) -> None:  # fmt: skip
    """Vehicle ``idx[j]`` gets target row ``rows[j]`` of ``t`` (``propagate[j]``: its FC_SP_PROPAGATE)."""
    b = np.asarray(idx, dtype=np.intp)
    r = np.asarray(rows, dtype=np.intp)
    kinds = [t.kind[k] for k in rows]
    not_pos = np.array([k != KIND_POSITION for k in kinds], dtype=bool)
    moving = t.has_velocity[r] | t.has_acceleration[r]
    extrapolate = not_pos | np.asarray(propagate, dtype=bool)
    _envelope(a, b, t, r, moving, extrapolate)
    a.ramp_active[b] = False
    a.yaw_rate_active[b] = False
    a.yaw_rate[b] = 0.0
    out = np.zeros((len(idx), spm.SETPOINT_SIZE))
    out[:, spm.R_D.start] = out[:, spm.R_D.start + 4] = out[:, spm.R_D.start + 8] = 1.0
    out[:, spm.MODE] = float(Mode.POSITION)
    state = a.state.data
    out[:, spm.X_D] = np.where(t.pos_used[r], t.position[r], state[b, SL_X])
    acc_only = np.array([k == KIND_ACCELERATION for k in kinds], dtype=bool) & ~t.has_velocity[r]
    out[:, spm.V_D] = np.where(acc_only[:, None], state[b, SL_V], t.velocity[r])
    out[:, spm.A_D] = t.acceleration[r]
    out[:, spm.PROPAGATE] = (moving & extrapolate).astype(np.float64)
    ref = a.yaw_ref[b].tolist()
    heading, heading_dot, yaws = [], [], []
    for j, (bj, rj) in enumerate(zip(idx, rows, strict=True)):
        given, rate = t.yaw[rj], t.yaw_rate[rj]
        rate = rate if rate is not None else 0.0
        if given is not None:
            yaw = given
        else:
            yaw = ref[j]
            if rate != 0.0:  # yaw ignored, yaw rate given: the heading integrates it (FleetArrays.integrate_yaw)
                a.yaw_rate[bj] = rate
                a.yaw_rate_active[bj] = True
        c, s_ = math.cos(yaw), math.sin(yaw)
        heading.append((c, s_, 0.0))
        heading_dot.append((-s_ * rate, c * rate, 0.0))
        yaws.append(yaw)
        a.replay_offboard(bj, t, rj, propagate[j])
    out[:, spm.B1_D] = heading
    out[:, spm.B1_D_DOT] = heading_dot
    a.yaw_ref[b] = yaws
    a.setpoint.data[b] = out
