"""Small dense linear algebra for the kernels: LU with partial pivoting and the matrix
exponential, written out for the 4x4 and 10x10 matrices of the integrators (no BLAS call
and no allocation per step)."""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel


@kernel(inline="always")
def lu_factor(a, piv):
    """In-place LU with partial pivoting of a small dense matrix; False if singular.

    The diagonal holds the pivots' reciprocals, so that the six solves of a step multiply
    instead of dividing (a division's latency, in a chain, was a quarter of their time)."""
    n = a.shape[0]
    for col in range(n):
        best = col
        for row in range(col + 1, n):
            if abs(a[row, col]) > abs(a[best, col]):
                best = row
        piv[col] = best
        if a[best, col] == 0.0 or not math.isfinite(a[best, col]):
            return False
        if best != col:
            for j in range(n):
                a[col, j], a[best, j] = a[best, j], a[col, j]
        inverse = 1.0 / a[col, col]
        a[col, col] = inverse
        for row in range(col + 1, n):
            a[row, col] *= inverse
            factor = a[row, col]
            for j in range(col + 1, n):
                a[row, j] -= factor * a[col, j]
    return True


@kernel(inline="always")
def lu_solve(a, piv, b):
    """Solve in place with the factors of :func:`lu_factor` (reciprocal pivots)."""
    n = a.shape[0]
    for i in range(n):
        j = piv[i]
        if j != i:
            b[i], b[j] = b[j], b[i]
    for i in range(n):
        for j in range(i):
            b[i] -= a[i, j] * b[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            b[i] -= a[i, j] * b[j]
        b[i] *= a[i, i]


# Higham's scaling and squaring with the [13/13] Pade approximant (Higham 2005, "The scaling
# and squaring method for the matrix exponential revisited", Table 2.3 and Algorithm 2.3, as
# scipy.linalg.expm takes it for norms above theta_9): its coefficients b_0..b_13, and the
# 1-norm up to which it is accurate to double precision unscaled.
_PADE13 = np.array([64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
                    129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
                    40840800.0, 960960.0, 16380.0, 182.0, 1.0])
_THETA13 = 5.371920351148152


@kernel
def _matmul(a, b, out):
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc


@kernel
def expm(a, out):
    """exp(a) of a square matrix into ``out`` (Higham's [13/13] Pade scaling and squaring);
    False if the Pade denominator is singular or the result is not finite.

    Written in loops, without numpy's array expressions, which take numba seconds to compile."""
    n = a.shape[0]
    norm = 0.0
    for j in range(n):
        column = 0.0
        for i in range(n):
            column += abs(a[i, j])
        norm = max(norm, column)
    squarings = max(0, int(math.ceil(math.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    scale = 0.5 ** squarings
    b = _PADE13
    a1 = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            a1[i, j] = a[i, j] * scale
    a2 = np.empty((n, n))
    a4 = np.empty((n, n))
    a6 = np.empty((n, n))
    _matmul(a1, a1, a2)
    _matmul(a2, a2, a4)
    _matmul(a4, a2, a6)
    # U = a1 (a6 (b13 a6 + b11 a4 + b9 a2) + b7 a6 + b5 a4 + b3 a2 + b1 I)
    # V =     a6 (b12 a6 + b10 a4 + b8 a2) + b6 a6 + b4 a4 + b2 a2 + b0 I
    inner_u = np.empty((n, n))
    inner_v = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            inner_u[i, j] = b[13] * a6[i, j] + b[11] * a4[i, j] + b[9] * a2[i, j]
            inner_v[i, j] = b[12] * a6[i, j] + b[10] * a4[i, j] + b[8] * a2[i, j]
    outer_u = np.empty((n, n))
    v = np.empty((n, n))
    _matmul(a6, inner_u, outer_u)
    _matmul(a6, inner_v, v)
    for i in range(n):
        for j in range(n):
            outer_u[i, j] += b[7] * a6[i, j] + b[5] * a4[i, j] + b[3] * a2[i, j]
            v[i, j] += b[6] * a6[i, j] + b[4] * a4[i, j] + b[2] * a2[i, j]
        outer_u[i, i] += b[1]
        v[i, i] += b[0]
    u = inner_u  # free again
    _matmul(a1, outer_u, u)
    # exp(a1) = (V - U)^-1 (V + U), column by column
    for i in range(n):
        for j in range(n):
            outer_u[i, j] = v[i, j] - u[i, j]
    piv = np.empty(n, dtype=np.int64)
    if not lu_factor(outer_u, piv):
        return False
    column = np.empty(n)
    for j in range(n):
        for i in range(n):
            column[i] = v[i, j] + u[i, j]
        lu_solve(outer_u, piv, column)
        for i in range(n):
            out[i, j] = column[i]
    for _ in range(squarings):
        _matmul(out, out, a1)
        for i in range(n):
            for j in range(n):
                out[i, j] = a1[i, j]
    for i in range(n):
        for j in range(n):
            if not math.isfinite(out[i, j]):
                return False
    return True
