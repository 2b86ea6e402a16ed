"""The closed loop: plant, controller, valve saturation and the integral-of-error state.

State y = [x1 position cm, x2 velocity cm/s, x3 load pressure N/cm^2, z = int(e1) cm s].
"""

from __future__ import annotations

from numba import njit

from .controllers import control_law
from .plant import plant_derivatives
from .reference import reference_at

N_STATES = 4


@njit(cache=True, inline="always")
def closed_loop_rhs(t, y, gains, ctrl, p, ref, load, u_max, out):
    """Write dy/dt at time ``t`` (s) into ``out``; return the applied valve input u (V)."""
    x1, x2, x3, z = y[0], y[1], y[2], y[3]
    r, r1, r2, r3 = reference_at(t, ref)
    u, _ = control_law(x1, x2, x3, z, r, r1, r2, r3, gains, ctrl, load, p)
    u = min(u_max, max(-u_max, u))
    out[0], out[1], out[2] = plant_derivatives(x1, x2, x3, u, load, p)
    out[3] = x1 - r
    return u
