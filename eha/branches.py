"""Branches of the model's limiters: sat(S/phi) and the valve saturation.

The integrator holds each branch fixed within a step, so that the right-hand side it
integrates is smooth, and ends its steps at the switching points. FREE means "the branch the
value is on", which is what the model itself (and every caller outside the integrator) uses.
"""

from __future__ import annotations

from ._jit import kernel

BELOW, INSIDE, ABOVE, FREE = -1, 0, 1, 2


@kernel(inline="always")
def branch_of(value, limit):
    """The branch of a limiter at +-``limit`` that ``value`` is on."""
    return ABOVE if value > limit else (BELOW if value < -limit else INSIDE)


@kernel(inline="always")
def limited(value, limit, branch=FREE):
    """min(limit, max(-limit, value)), continued analytically along ``branch``."""
    if branch == FREE:
        branch = branch_of(value, limit)
    return value if branch == INSIDE else branch * limit


@kernel(inline="always")
def limiter_margin(value, limit, branch):
    """How far ``value`` is from leaving ``branch`` of a limiter at +-limit (> 0: still on it)."""
    if branch == FREE:
        return 1e300
    if branch == INSIDE:
        return limit - abs(value)
    return branch * value - limit

