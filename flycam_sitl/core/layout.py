"""The packed float64 rows the kernels read: one table of named offsets per row, the only place offsets are written.

Three rows, named as the kernels name them:

- ``p``: the airframe (``Airframe.packed``), offsets ``P_*``, size ``P_SIZE``;
- ``s``: one vehicle's rigid-body state (``VehicleState.data[b]``), offsets ``S_*``, size ``STATE_SIZE``;
- ``q``: one vehicle's controller setpoint (``Setpoint.data[b]``), offsets ``Q_*``, size ``SETPOINT_SIZE``.

Each ``*_FIELDS`` table lists ``(name, offset, width)``; an offset is the index of the field's first element, a block
of 3 is a vector, of 9 a row-major 3x3 matrix, of 16 a row-major 4x4 matrix. The offsets are module-level ints, so
numba compiles ``p[P_KX]`` or ``q[Q_X_D + 1]`` to a constant index (no cost against a bare number).
tests/test_core_physics.py checks that every table is contiguous, has no overlap and adds up to its row size.
"""

from __future__ import annotations

# ---------------------------------------------------------------- p: airframe (Airframe.packed)
P_MASS = 0  # m (kg)
P_GRAVITY = 1  # g (m/s^2)
P_J = 2  # inertia J (3x3, kg m^2)
P_JINV = 11  # J^-1 (3x3)
P_ALLOC = 20  # eq. 12 allocation: rotor thrusts -> (f, M1, M2, M3) (4x4)
P_ALLOC_INV = 36  # its inverse (4x4)
P_FMAX = 52  # f_max per rotor (N)
P_TAU_MOTOR = 53  # motor time constant (s)
P_KX = 54  # Lee gains k_x, k_v, k_R, k_Omega
P_KV = 55
P_KR = 56
P_KOMEGA = 57
P_DRAG = 58  # linear drag (N per m/s)
P_FMIN = 59  # f_min per rotor (N)
P_SIZE = 60

AIRFRAME_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("mass", P_MASS, 1),
    ("gravity", P_GRAVITY, 1),
    ("J", P_J, 9),
    ("J_inv", P_JINV, 9),
    ("alloc", P_ALLOC, 16),
    ("alloc_inv", P_ALLOC_INV, 16),
    ("f_max", P_FMAX, 1),
    ("tau_motor", P_TAU_MOTOR, 1),
    ("k_x", P_KX, 1),
    ("k_v", P_KV, 1),
    ("k_R", P_KR, 1),
    ("k_Omega", P_KOMEGA, 1),
    ("drag", P_DRAG, 1),
    ("f_min", P_FMIN, 1),
)

# ---------------------------------------------------------------- s: vehicle state (NED world, FRD body, SI)
S_X = 0  # position (3)
S_V = 3  # velocity (3)
S_R = 6  # body-to-world rotation (3x3)
S_OMEGA = 15  # body angular velocity (3)
S_ROTOR = 18  # actual rotor thrusts 1..4 after motor lag (4, N)
S_LANDED = 22  # 1.0 while resting on the ground
STATE_SIZE = 23

STATE_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("x", S_X, 3),
    ("v", S_V, 3),
    ("R", S_R, 9),
    ("omega", S_OMEGA, 3),
    ("rotor", S_ROTOR, 4),
    ("landed", S_LANDED, 1),
)

# ---------------------------------------------------------------- q: setpoint (core/setpoint.py explains the modes)
Q_MODE = 0  # setpoint.Mode as a float
Q_PROPAGATE = 1  # 1.0: the kernel extrapolates x_d, v_d between updates
Q_X_D = 2  # x_d, v_d, a_d, j_d, s_d (3 each)
Q_V_D = 5
Q_A_D = 8
Q_J_D = 11
Q_S_D = 14
Q_B1_D = 17  # b1_d and its two derivatives (3 each)
Q_B1_D_DOT = 20
Q_B1_D_DDOT = 23
Q_R_D = 26  # R_d (3x3)
Q_OMEGA_D = 35  # omega_d (3)
Q_THRUST = 38  # collective thrust (N)
SETPOINT_SIZE = 39

SETPOINT_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("mode", Q_MODE, 1),
    ("propagate", Q_PROPAGATE, 1),
    ("x_d", Q_X_D, 3),
    ("v_d", Q_V_D, 3),
    ("a_d", Q_A_D, 3),
    ("j_d", Q_J_D, 3),
    ("s_d", Q_S_D, 3),
    ("b1_d", Q_B1_D, 3),
    ("b1_d_dot", Q_B1_D_DOT, 3),
    ("b1_d_ddot", Q_B1_D_DDOT, 3),
    ("R_d", Q_R_D, 9),
    ("omega_d", Q_OMEGA_D, 3),
    ("thrust", Q_THRUST, 1),
)


def block(offset: int, width: int) -> slice:
    """The slice of a field of ``width`` elements at ``offset`` (for numpy code; kernels use the int offsets)."""
    return slice(offset, offset + width)
