"""Rigid-body dynamics of eq. 11 (Lee 2010) and one fixed RK4 step that keeps R on SO(3), plus ground contact.

    dx/dt = v,   m dv/dt = m g e3 - f R e3 - c_d v,   dR/dt = R hat(Omega),   J dOmega/dt = M - Omega x J Omega

(NED world, e3 down; c_d is an optional linear drag, 0 for the paper's model.) The wrench (f, M) is held constant
over the step (zero-order hold of the rotor thrusts). After the step R is pulled back onto SO(3) by one Newton
iteration of the polar decomposition, which leaves ||R^T R - I|| at round-off level forever.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core._jit import inline_jit
from flycam_sitl.core.layout import P_DRAG, P_GRAVITY, P_J, P_JINV, P_MASS
from flycam_sitl.core.vec3 import (
    Mat,
    Vec,
    add,
    axpy,
    col,
    cross,
    mat_at,
    mat_axpy,
    matvec,
    mul_hat,
    reorthonormalize,
    scale,
)

F64 = NDArray[np.float64]


@inline_jit
def derivative(p: F64, v: Vec, R: Mat, om: Vec, f: float, M: Vec) -> tuple[Vec, Vec, Mat, Vec]:  # noqa: N803
    m = p[P_MASS]
    g = p[P_GRAVITY]
    J = mat_at(p, P_J)  # noqa: N806
    Jinv = mat_at(p, P_JINV)  # noqa: N806
    re3 = col(R, 2)
    acc = axpy(-f / m, re3, axpy(-p[P_DRAG] / m, v, (0.0, 0.0, g)))
    rdot = mul_hat(R, om)
    domega = matvec(Jinv, add(M, scale(-1.0, cross(om, matvec(J, om)))))
    return v, acc, rdot, domega


@inline_jit
def rk4_step(
    p: F64, x: Vec, v: Vec, R: Mat, om: Vec, f: float, M: Vec, dt: float  # noqa: N803
) -> tuple[Vec, Vec, Mat, Vec]:
    h2 = 0.5 * dt
    k1x, k1v, k1r, k1w = derivative(p, v, R, om, f, M)
    k2x, k2v, k2r, k2w = derivative(p, axpy(h2, k1v, v), mat_axpy(h2, k1r, R), axpy(h2, k1w, om), f, M)
    k3x, k3v, k3r, k3w = derivative(p, axpy(h2, k2v, v), mat_axpy(h2, k2r, R), axpy(h2, k2w, om), f, M)
    k4x, k4v, k4r, k4w = derivative(p, axpy(dt, k3v, v), mat_axpy(dt, k3r, R), axpy(dt, k3w, om), f, M)
    s = dt / 6.0
    xn = axpy(s, add(add(k1x, scale(2.0, add(k2x, k3x))), k4x), x)
    vn = axpy(s, add(add(k1v, scale(2.0, add(k2v, k3v))), k4v), v)
    rsum = mat_axpy(1.0, k1r, mat_axpy(2.0, k2r, mat_axpy(2.0, k3r, k4r)))
    rn = reorthonormalize(mat_axpy(s, rsum, R))
    wn = axpy(s, add(add(k1w, scale(2.0, add(k2w, k3w))), k4w), om)
    return xn, vn, rn, wn


@inline_jit
def level_with_yaw(R: Mat) -> Mat:  # noqa: N803
    """The rotation with R's heading and zero roll and pitch (a vehicle resting flat on the ground)."""
    yaw = math.atan2(R[1][0], R[0][0])
    c = math.cos(yaw)
    s = math.sin(yaw)
    return ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
