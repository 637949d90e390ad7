"""Lee, Leok & McClamroch 2010 geometric tracking controller on SE(3), as scalar numba kernels.

World frame NED (e3 down), body FRD, so the equations are exactly those of the paper:

    e_x = x - x_d,  e_v = v - v_d,  A = -k_x e_x - k_v e_v - m g e3 + m a_d
    f = -A . R e3,  b3_c = -A / |A|,  b2_c = (b3_c x b1_d) / |b3_c x b1_d|,  R_c = [b2_c x b3_c, b2_c, b3_c]
    e_R = vee(R_c^T R - R^T R_c) / 2,  e_Omega = Omega - R^T R_c Omega_c
    M = -k_R e_R - k_Omega e_Omega + Omega x J Omega - J (hat(Omega) R^T R_c Omega_c - R^T R_c dOmega_c)

Omega_c and dOmega_c come from the analytic first and second time derivatives of R_c, obtained from the derivatives
of A (using the model's acceleration under the commanded thrust, and the reference jerk j_d and snap s_d) and of b1_d,
as in the paper's appendix. They are what lets the controller track Lee's case-1 helix to millimetres.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core._jit import inline_jit
from flycam_sitl.core.layout import P_FMAX, P_FMIN, P_GRAVITY, P_J, P_KOMEGA, P_KR, P_KV, P_KX, P_MASS
from flycam_sitl.core.vec3 import (
    Mat,
    Vec,
    add,
    col,
    cross,
    dot,
    from_cols,
    hat,
    mat_at,
    mat_sub,
    matmul,
    matvec,
    norm,
    scale,
    sub,
    tmatmul,
    vee_skew,
)

F64 = NDArray[np.float64]
_EPS = 1e-9


@inline_jit
def _unit_derivs(w: Vec, wd: Vec, wdd: Vec) -> tuple[Vec, Vec, Vec]:
    """u = w/|w| and its first two time derivatives."""
    n = norm(w)
    n3 = n * n * n
    wwd = dot(w, wd)
    u = scale(1.0 / n, w)
    ud = sub(scale(1.0 / n, wd), scale(wwd / n3, w))
    c = (dot(wd, wd) + dot(w, wdd)) / n3 - 3.0 * wwd * wwd / (n3 * n * n)
    udd = sub(sub(scale(1.0 / n, wdd), scale(2.0 * wwd / n3, wd)), scale(c, w))
    return u, ud, udd


@inline_jit
def attitude_moment(p: F64, R: Mat, om: Vec, Rc: Mat, omc: Vec, domc: Vec) -> Vec:  # noqa: N803
    """Lee 2010 attitude tracking moment for desired attitude Rc with angular velocity omc and acceleration domc."""
    J = mat_at(p, P_J)  # noqa: N806
    k_r = p[P_KR]
    k_om = p[P_KOMEGA]
    e_r = vee_skew(tmatmul(Rc, R))
    rtrc = tmatmul(R, Rc)
    omc_b = matvec(rtrc, omc)
    e_om = sub(om, omc_b)
    jom = matvec(J, om)
    ff = matvec(J, sub(cross(om, omc_b), matvec(rtrc, domc)))
    return sub(add(add(scale(-k_r, e_r), scale(-k_om, e_om)), cross(om, jom)), ff)


@inline_jit
def rate_moment(p: F64, om: Vec, omd: Vec) -> Vec:
    """Body-rate tracking: M = -k_Omega (Omega - Omega_d) + Omega x J Omega."""
    J = mat_at(p, P_J)  # noqa: N806
    return add(scale(-p[P_KOMEGA], sub(om, omd)), cross(om, matvec(J, om)))


@inline_jit
def _desired_attitude(
    R: Mat, b3: Vec, b3d: Vec, b3dd: Vec, b1d: Vec, b1d_dot: Vec, b1d_ddot: Vec  # noqa: N803
) -> tuple[Mat, Vec, Vec]:
    """R_c = [b2_c x b3_c, b2_c, b3_c] from the thrust axis b3_c and b1_d (with their derivatives), and the
    Omega_c, dOmega_c of its analytic derivatives."""
    C = cross(b3, b1d)  # noqa: N806
    if norm(C) > _EPS:
        Cd = add(cross(b3d, b1d), cross(b3, b1d_dot))  # noqa: N806
        Cdd = add(add(cross(b3dd, b1d), scale(2.0, cross(b3d, b1d_dot))), cross(b3, b1d_ddot))  # noqa: N806
    else:  # b1_d parallel to the thrust axis: keep the current heading
        C = cross(b3, col(R, 0))  # noqa: N806
        Cd = (0.0, 0.0, 0.0)  # noqa: N806
        Cdd = (0.0, 0.0, 0.0)  # noqa: N806
    b2, b2d, b2dd = _unit_derivs(C, Cd, Cdd)
    b1 = cross(b2, b3)
    b1dot = add(cross(b2d, b3), cross(b2, b3d))
    b1ddot = add(add(cross(b2dd, b3), scale(2.0, cross(b2d, b3d))), cross(b2, b3dd))
    Rc = from_cols(b1, b2, b3)  # noqa: N806
    Rc_dot = from_cols(b1dot, b2d, b3d)  # noqa: N806
    Rc_ddot = from_cols(b1ddot, b2dd, b3dd)  # noqa: N806
    omc = vee_skew(tmatmul(Rc, Rc_dot))
    h = hat(omc)
    domc = vee_skew(mat_sub(tmatmul(Rc, Rc_ddot), matmul(h, h)))
    return Rc, omc, domc


@inline_jit
def position_control(
    p: F64,
    x: Vec,
    v: Vec,
    R: Mat,  # noqa: N803
    om: Vec,
    xd: Vec,
    vd: Vec,
    ad: Vec,
    jd: Vec,
    sd: Vec,
    b1d: Vec,
    b1d_dot: Vec,
    b1d_ddot: Vec,
) -> tuple[float, Vec, Mat]:
    """Lee 2010 position tracking: returns (f, M, R_c)."""
    m = p[P_MASS]
    g = p[P_GRAVITY]
    k_x = p[P_KX]
    k_v = p[P_KV]
    e3 = (0.0, 0.0, 1.0)
    ex = sub(x, xd)
    ev = sub(v, vd)
    A = add(add(scale(-k_x, ex), scale(-k_v, ev)), scale(m, sub(ad, scale(g, e3))))  # noqa: N806
    re3 = col(R, 2)
    f = -dot(A, re3)
    # derivatives of A from the model acceleration under this thrust (Lee 2010, appendix), limited to the collective
    # thrust the rotors can really give (a unidirectional rotor cannot pull)
    fm = min(max(f, 4.0 * p[P_FMIN]), 4.0 * p[P_FMAX])
    acc = sub(scale(g, e3), scale(fm / m, re3))
    ea = sub(acc, ad)
    Ad = add(add(scale(-k_x, ev), scale(-k_v, ea)), scale(m, jd))  # noqa: N806
    re3_dot = matvec(R, cross(om, e3))
    f_dot = -dot(Ad, re3) - dot(A, re3_dot) if fm == f else 0.0
    acc_dot = sub(scale(-f_dot / m, re3), scale(fm / m, re3_dot))
    ej = sub(acc_dot, jd)
    Add = add(add(scale(-k_x, ea), scale(-k_v, ej)), scale(m, sd))  # noqa: N806
    if norm(A) > _EPS and math.isfinite(norm(A)):
        b3, b3d, b3dd = _unit_derivs(scale(-1.0, A), scale(-1.0, Ad), scale(-1.0, Add))
    else:  # commanded free fall: keep the current thrust axis
        b3, b3d, b3dd = re3, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    Rc, omc, domc = _desired_attitude(R, b3, b3d, b3dd, b1d, b1d_dot, b1d_ddot)  # noqa: N806
    M = attitude_moment(p, R, om, Rc, omc, domc)  # noqa: N806
    return f, M, Rc

