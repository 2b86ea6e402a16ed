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


def sampled_reference_sse(scenario: Scenario, controller, gains, rtol: float = REFERENCE_RTOL,
                          atol=REFERENCE_ATOL[:3]) -> float:
    """SSE of the sampled-data loop by its definition, independently of eha.sampled.

    At t_k = k Tc the law (its plain-Python source) reads the states, the reference and the
    load there and its own z_k, saturates and holds u_k; z_{k+1} = z_k + Tc (x1 - r)(t_k).
    Between samples LSODA (scipy's odeint) integrates the plant's plain-Python right-hand side
    with u_k, sampling the states at the SSE grid points inside [t_k, t_{k+1}).
    """
    from scipy.integrate import odeint

    from eha.controllers import control_law
    from eha.load import load_at
    from eha.plant import plant_derivatives
    from eha.reference import reference_at

    ctrl = make_controller(controller)
    g = np.asarray(gains, dtype=np.float64)
    c, pm, p = ctrl.packed(), scenario.controller_model.packed(), scenario.plant.packed()
    ref, lp, base = scenario.reference.packed(), scenario.load.packed(), float(scenario.disturbance)
    u_max, tc, duration = scenario.plant.saturation, float(ctrl.sample_time), scenario.duration
    t_samples = scenario.sample_times()
    r_samples = reference_series(t_samples, ref)[:, 0]
    jumps = list(scenario.load.breakpoints(duration))
    rhs = plant_derivatives.py_func

    y = np.zeros(3)
    z = 0.0
    x1 = np.full(t_samples.shape, np.nan)
    k = 0
    while k * tc < duration - 1e-12:
        t_k, t_next = k * tc, min((k + 1) * tc, duration)
        r, r1, r2, r3 = reference_at(t_k, ref)
        u_demand, _ = control_law.py_func(y[0], y[1], y[2], z, r, r1, r2, r3, g, c, load_at(t_k, base, lp), pm)
        u = min(u_max, max(-u_max, u_demand))
        z += tc * (y[0] - r)
        inside = t_samples[(t_samples >= t_k - 1e-12) & (t_samples < t_next - 1e-12)]
        times = np.unique(np.concatenate([[t_k], inside, [t_next]]))
        crit = [t for t in jumps if t_k < t < t_next]
        sol = odeint(lambda yy, t: rhs(yy[0], yy[1], yy[2], u, load_at(t, base, lp), p), y, times,
                     rtol=rtol, atol=atol, tcrit=crit or None, mxstep=100000)
        idx = np.searchsorted(t_samples, times[:-1] - 1e-12)
        for i, t in zip(idx, times[:-1]):
            if i < t_samples.size and abs(t_samples[i] - t) < 1e-12:
                x1[i] = sol[list(times).index(t), 0]
        y = sol[-1].copy()
        if not np.all(np.isfinite(y)) or abs(y[0]) > scenario.solver.position_limit:
            return float("inf")
        k += 1
    if not np.all(np.isfinite(x1)):
        return float("inf")
    return float(np.sum((x1 - r_samples) ** 2))
