"""Scalar 3-vector and 3x3-matrix helpers for the numba kernels.

Vectors are 3-tuples of floats and matrices are 3-tuples of rows, so the kernels keep every temporary on the stack
(no heap allocation per vehicle-step). These functions are compiled with ``numba.njit(inline="always")`` and are also
callable from plain Python for testing.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flycam_sitl.core._jit import inline_jit

Vec = tuple[float, float, float]
Mat = tuple[Vec, Vec, Vec]
F64 = NDArray[np.float64]


@inline_jit
def vec_at(a: F64, i: int) -> Vec:
    """The 3-vector stored at a[i:i+3] of a packed row (offsets: core/layout.py)."""
    return (a[i], a[i + 1], a[i + 2])


@inline_jit
def mat_at(a: F64, i: int) -> Mat:
    """The row-major 3x3 matrix stored at a[i:i+9] of a packed row."""
    return ((a[i], a[i + 1], a[i + 2]), (a[i + 3], a[i + 4], a[i + 5]), (a[i + 6], a[i + 7], a[i + 8]))


@inline_jit
def put_vec(a: F64, i: int, v: Vec) -> None:
    """Write a 3-vector to a[i:i+3]."""
    a[i], a[i + 1], a[i + 2] = v


@inline_jit
def put_mat(a: F64, i: int, m: Mat) -> None:
    """Write a 3x3 matrix to a[i:i+9], row-major."""
    put_vec(a, i, m[0])
    put_vec(a, i + 3, m[1])
    put_vec(a, i + 6, m[2])



@inline_jit
def add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@inline_jit
def sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@inline_jit
def scale(s: float, a: Vec) -> Vec:
    return (s * a[0], s * a[1], s * a[2])


@inline_jit
def axpy(s: float, a: Vec, b: Vec) -> Vec:
    """s * a + b."""
    return (s * a[0] + b[0], s * a[1] + b[1], s * a[2] + b[2])


@inline_jit
def dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@inline_jit
def cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@inline_jit
def norm(a: Vec) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@inline_jit
def matvec(m: Mat, a: Vec) -> Vec:
    return (dot(m[0], a), dot(m[1], a), dot(m[2], a))


@inline_jit
def col(m: Mat, j: int) -> Vec:
    return (m[0][j], m[1][j], m[2][j])


@inline_jit
def tmatvec(m: Mat, a: Vec) -> Vec:
    """m^T a."""
    return (
        m[0][0] * a[0] + m[1][0] * a[1] + m[2][0] * a[2],
        m[0][1] * a[0] + m[1][1] * a[1] + m[2][1] * a[2],
        m[0][2] * a[0] + m[1][2] * a[1] + m[2][2] * a[2],
    )


@inline_jit
def transpose(m: Mat) -> Mat:
    return (col(m, 0), col(m, 1), col(m, 2))


@inline_jit
def matmul(a: Mat, b: Mat) -> Mat:
    bt = transpose(b)
    return (
        (dot(a[0], bt[0]), dot(a[0], bt[1]), dot(a[0], bt[2])),
        (dot(a[1], bt[0]), dot(a[1], bt[1]), dot(a[1], bt[2])),
        (dot(a[2], bt[0]), dot(a[2], bt[1]), dot(a[2], bt[2])),
    )


@inline_jit
def tmatmul(a: Mat, b: Mat) -> Mat:
    """a^T b."""
    return matmul(transpose(a), b)


@inline_jit
def from_cols(c0: Vec, c1: Vec, c2: Vec) -> Mat:
    return ((c0[0], c1[0], c2[0]), (c0[1], c1[1], c2[1]), (c0[2], c1[2], c2[2]))


@inline_jit
def mat_axpy(s: float, a: Mat, b: Mat) -> Mat:
    """s * a + b."""
    return (axpy(s, a[0], b[0]), axpy(s, a[1], b[1]), axpy(s, a[2], b[2]))


@inline_jit
def mat_sub(a: Mat, b: Mat) -> Mat:
    return (sub(a[0], b[0]), sub(a[1], b[1]), sub(a[2], b[2]))


@inline_jit
def hat(w: Vec) -> Mat:
    return ((0.0, -w[2], w[1]), (w[2], 0.0, -w[0]), (-w[1], w[0], 0.0))


@inline_jit
def vee(m: Mat) -> Vec:
    return (m[2][1], m[0][2], m[1][0])


@inline_jit
def vee_skew(m: Mat) -> Vec:
    """vee of the skew part: vee((m - m^T) / 2)."""
    return (0.5 * (m[2][1] - m[1][2]), 0.5 * (m[0][2] - m[2][0]), 0.5 * (m[1][0] - m[0][1]))


@inline_jit
def mul_hat(m: Mat, w: Vec) -> Mat:
    """m @ hat(w), whose column j is a cross product of the rows with w."""
    return (cross(m[0], w), cross(m[1], w), cross(m[2], w))


@inline_jit
def reorthonormalize(m: Mat) -> Mat:
    """One Newton step towards the polar factor: m (3 I - m^T m) / 2. Quadratic convergence near SO(3)."""
    mtm = tmatmul(m, m)
    c = (
        (3.0 - mtm[0][0], -mtm[0][1], -mtm[0][2]),
        (-mtm[1][0], 3.0 - mtm[1][1], -mtm[1][2]),
        (-mtm[2][0], -mtm[2][1], 3.0 - mtm[2][2]),
    )
    p = matmul(m, c)
    return (scale(0.5, p[0]), scale(0.5, p[1]), scale(0.5, p[2]))
