"""The closed loop: plant, controller, valve saturation and the integral-of-error state.

State y = [x1 position cm, x2 velocity cm/s, x3 load pressure N/cm^2, z = int(e1) cm s].
The controller is designed on the plant model ``pm``; the plant that moves is ``p`` (the same
array unless the plant is uncertain).
"""

from __future__ import annotations

from ._jit import kernel
from .branches import FREE, limited
from .controllers import control_law
from .load import load_at
from .plant import plant_derivatives
from .reference import reference_at

N_STATES = 4


@kernel(inline="always")
def inputs_at(t, ref, base_load, lp):
    """The exogenous inputs at time ``t`` (s): r, r', r'', r''' and the load force F_L (N)."""
    r, r1, r2, r3 = reference_at(t, ref)
    return r, r1, r2, r3, load_at(t, base_load, lp)


@kernel(inline="always")
def closed_loop_rhs_at_inputs(y, r, r1, r2, r3, load, gains, ctrl, pm, p, u_max, out, layer=FREE, valve=FREE):
    """Write dy/dt into ``out`` given the reference, its first three derivatives and the load
    at the current time (so that the integrator can share one evaluation of them between
    stages at the same time); return the valve demand u_d (V) and the sliding variable S.

    ``layer`` and ``valve`` hold the branches of sat(S/phi) and of the valve limit fixed (FREE:
    the branches the state is on).
    """
    x1, x2, x3, z = y[0], y[1], y[2], y[3]
    u_demand, S = control_law(x1, x2, x3, z, r, r1, r2, r3, gains, ctrl, load, pm, layer)
    u = limited(u_demand, u_max, valve)
    out[0], out[1], out[2] = plant_derivatives(x1, x2, x3, u, load, p)
    out[3] = x1 - r
    return u_demand, S


@kernel(inline="always")
def closed_loop_rhs(t, y, gains, ctrl, pm, p, ref, base_load, lp, u_max, out):
    """Write dy/dt at time ``t`` (s) into ``out``; return the valve demand u_d (V) and S."""
    r, r1, r2, r3, load = inputs_at(t, ref, base_load, lp)
    return closed_loop_rhs_at_inputs(y, r, r1, r2, r3, load, gains, ctrl, pm, p, u_max, out)
