"""A converged reference solution of the closed loop: scipy's LSODA at tight tolerances.

The same compiled right-hand side, :func:`eha.closed_loop.closed_loop_rhs`, is called from
Python and integrated edge to edge of the reference (its third derivative jumps at the square
wave's edges), with the states sampled at t_k = k Ts, so the SSE of eq. (24) can be compared
with the compiled integrator's.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from eha.closed_loop import N_STATES, closed_loop_rhs
from eha.controllers import make_controller
from eha.reference import reference_series
from eha.scenario import Scenario

REFERENCE_RTOL = 1e-10
# Absolute tolerances well below any resolution the SSE needs (cm, cm/s, N/cm^2, cm s).
REFERENCE_ATOL = (1e-12, 1e-11, 1e-8, 1e-14)


def lsoda_sse(scenario: Scenario, controller, gains, rtol: float = REFERENCE_RTOL,
              atol=REFERENCE_ATOL, rhs=closed_loop_rhs) -> tuple[float, int]:
    """SSE of one gain set by LSODA, integrated edge to edge; also the number of RHS calls.

    ``rhs`` may be ``closed_loop_rhs.py_func`` for a plain-Python right-hand side.
    """
    ctrl = make_controller(controller)
    g = np.asarray(gains, dtype=np.float64)
    c, p, ref = ctrl.packed(), scenario.plant.packed(), scenario.reference.packed()
    pm, lp = scenario.controller_model.packed(), scenario.load.packed()
    load, u_max = float(scenario.disturbance), scenario.plant.saturation
    t_samples = scenario.sample_times()
    r = reference_series(t_samples, ref)[:, 0]
    edges = list(scenario.breakpoints()) + [scenario.duration]
    edges = sorted(set([0.0] + [float(e) for e in edges]))
    atol_arr = np.broadcast_to(np.asarray(atol, dtype=np.float64), (N_STATES,)).copy()

    def f(t, y):
        out = np.empty(N_STATES)
        rhs(t, y, g, c, pm, p, ref, load, lp, u_max, out)
        return out

    y = np.zeros(N_STATES)
    x1 = np.full(t_samples.shape, np.nan)
    n_eval = 0
    for a, b in zip(edges[:-1], edges[1:]):
        # Samples on [a, b]; one at an edge is taken from both sides, which agree (y is
        # continuous), and the later segment's value is kept.
        inside = t_samples[(t_samples >= a) & (t_samples <= b)]
        t_eval = np.unique(np.concatenate([[a], inside, [b]]))
        sol = solve_ivp(f, (a, b), y, method="LSODA", t_eval=t_eval, rtol=rtol, atol=atol_arr)
        n_eval += sol.nfev
        if sol.status != 0 or not np.all(np.isfinite(sol.y)):
            return float("inf"), n_eval
        idx = np.searchsorted(t_samples, sol.t)
        ok = (idx < t_samples.size) & np.isclose(t_samples[np.minimum(idx, t_samples.size - 1)], sol.t, rtol=0, atol=1e-12)
        x1[idx[ok]] = sol.y[0, ok]
        y = sol.y[:, -1].copy()
    if not np.all(np.isfinite(x1)):
        return float("inf"), n_eval
    return float(np.sum((x1 - r) ** 2)), n_eval
