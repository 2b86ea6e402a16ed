"""A fresh kernel with ``inline="always"`` helpers, for the tests of eha's compile passes: a
callee with a loop and branches (many blocks, many variables), inlined at three sites, with a
helper of its own inlined into it, as the integrator's closed loop is."""

from __future__ import annotations

import math

import numba

#: (x0, k) arguments the tests call the kernel with
ARGUMENTS = [(3.0, 4), (-2.0, 6), (0.3, 5)]


def make_kernel():
    """A new dispatcher each call (nothing compiled or cached yet)."""

    @numba.njit(inline="always")
    def limited(x, lo, hi):
        return min(hi, max(lo, x))

    @numba.njit(inline="always")
    def step(x, k):
        acc = 0.0
        for j in range(k):
            if x > 1.0:
                acc += math.sqrt(x) * j
            elif x < -1.0:
                acc -= limited(x * j, -5.0, 5.0)
            else:
                acc += x * x - j
            x = 0.5 * x + 0.1 * acc
        return acc, x

    @numba.njit
    def kernel(x0, k):
        a, x = step(x0, k)
        b, x = step(x, k + 1)
        c, x = step(-x, k + 2)
        return a + b + c + x

    return kernel
