"""Sampled-data control: the control law at t_k = k Tc, its output held until t_{k+1}.

At each controller sample the law reads x1, x2, x3, the reference r..r''' and the load (for
feedforward) at t_k and its own integral state z_k; it computes u_k, saturated, and holds it
on [t_k, t_{k+1}) (zero-order hold); z_0 = 0 and z_{k+1} = z_k + Tc (x1(t_k) - r(t_k)).

Between samples the plant, eq. (1)-(3), is driven by a constant input: its right-hand side is
smooth and not stiff (the hydraulic mode is at about 1100 rad/s), so an explicit embedded
Runge-Kutta pair (Dormand and Prince 5(4)) under error control integrates it. Steps end
exactly on the controller samples, on the SSE samples (so the output needs no interpolation)
and on the load's jumps. The one kink left, max(Pa - x3, 0) when the load pressure reaches the
supply pressure, is handled by the error control (only poor gains go there).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .closed_loop import inputs_at
from .controllers import control_law
from .integrator import DIVERGED, OK, SAFETY, STEP_LIMIT, STEP_UNDERFLOW, step_divisor
from .load import load_at
from .plant import parameter_values, plant_derivatives

# Dormand-Prince 5(4) (Hairer, Norsett and Wanner, Solving ODEs I, Table II.5.2).
C2, C3, C4, C5 = 0.2, 0.3, 0.8, 8.0 / 9.0
A21 = 0.2
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63, A64, A65 = 9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0
B1, B3, B4, B5, B6 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
E1, E3, E4, E5, E6, E7 = (71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0,
                          22.0 / 525.0, -1.0 / 40.0)
H_FIRST = 1e-4  # first step, s; the error control sets the rest
_EPS = np.finfo(np.float64).eps


@kernel(inline="always")
def _plant(t, y, u, base_load, lp, p):
    return plant_derivatives(y[0], y[1], y[2], u, load_at(t, base_load, lp), p)


@kernel(inline="always")
def _point(y, h, k1, a1, k2, a2, k3, a3, k4, a4, k5, a5):
    """y + h (a1 k1 + ... + a5 k5) for 3-tuples (a zero coefficient drops its term)."""
    return (y[0] + h * (a1 * k1[0] + a2 * k2[0] + a3 * k3[0] + a4 * k4[0] + a5 * k5[0]),
            y[1] + h * (a1 * k1[1] + a2 * k2[1] + a3 * k3[1] + a4 * k4[1] + a5 * k5[1]),
            y[2] + h * (a1 * k1[2] + a2 * k2[2] + a3 * k3[2] + a4 * k4[2] + a5 * k5[2]))


@kernel(inline="always")
def _dopri_step(t, h, t_end, y, k1, u, base_load, lp, p, rtol, atol):
    """One Dormand-Prince step from (t, y) with k1 = f(t, y), states as 3-tuples (kept in
    registers). ``t_end`` is the time of the last stages: t + h, or just below it when the
    step ends on a load jump. Returns the 5th-order solution, f there (first same as last)
    and the scaled error norm (``inf`` when not finite)."""
    k2 = _plant(t + C2 * h, _point(y, h, k1, A21, k1, 0.0, k1, 0.0, k1, 0.0, k1, 0.0), u, base_load, lp, p)
    k3 = _plant(t + C3 * h, _point(y, h, k1, A31, k2, A32, k1, 0.0, k1, 0.0, k1, 0.0), u, base_load, lp, p)
    k4 = _plant(t + C4 * h, _point(y, h, k1, A41, k2, A42, k3, A43, k1, 0.0, k1, 0.0), u, base_load, lp, p)
    k5 = _plant(t + C5 * h, _point(y, h, k1, A51, k2, A52, k3, A53, k4, A54, k1, 0.0), u, base_load, lp, p)
    k6 = _plant(t_end, _point(y, h, k1, A61, k2, A62, k3, A63, k4, A64, k5, A65), u, base_load, lp, p)
    y_new = _point(y, h, k1, B1, k3, B3, k4, B4, k5, B5, k6, B6)
    k7 = _plant(t_end, y_new, u, base_load, lp, p)
    norm = 0.0
    for i in range(3):
        err = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i])
        scale = atol[i] + rtol * max(abs(y[i]), abs(y_new[i]))
        norm += (err / scale) ** 2
    norm = math.sqrt(norm / 3.0)
    return y_new, k7, (norm if math.isfinite(norm) else math.inf)


@kernel
def integrate_sampled(gains, ctrl, pm, p, ref, base_load, lp, u_max, duration, sample_time, r_samples,
                      breakpoints, rtol, atol, h_max, max_steps, position_limit, samples_out, controls_out):
    """Simulate the sampled-data closed loop from rest over [0, duration] and score it.

    The arguments are those of :func:`eha.integrator.integrate` (``ctrl[5]`` is the controller
    period Tc, s; ``breakpoints`` the times where the load may jump), plus ``controls_out``,
    an (n_samples, 3) buffer for the held u, the law's demand u_d and its S at the SSE
    samples (or a (0, 3) array to skip).

    Returns
    -------
    sse : float
        Sum over the samples t_j = j Ts of (x1 - r)^2, cm^2; ``inf`` unless the status is OK.
    status : int
        OK, DIVERGED, STEP_LIMIT or STEP_UNDERFLOW.
    n_steps : int
        Runge-Kutta steps attempted.
    """
    tc = ctrl[5]
    p = parameter_values(p)  # values, not an array the stage buffers might alias
    atol = (atol[0], atol[1], atol[2])
    n_samples = int(round(duration / sample_time))
    store = samples_out.shape[0] >= n_samples and controls_out.shape[0] >= n_samples
    n_ctrl = int(math.ceil(duration / tc - 1e-9))  # samples k Tc < duration
    y = (0.0, 0.0, 0.0)
    z = 0.0
    sse = 0.0
    next_sample = 0
    n_bp = breakpoints.shape[0]
    segment = 0
    n_steps = 0
    # the budget counts the steps beyond those the sample grids force
    max_steps = max_steps + n_ctrl + n_samples
    h = min(H_FIRST, h_max)
    for kc in range(n_ctrl):
        t = kc * tc
        t_next = min((kc + 1) * tc, duration)
        tol = 1e-12 * max(1.0, t_next)
        r, r1, r2, r3, load = inputs_at(t, ref, base_load, lp)
        u_demand, S = control_law(y[0], y[1], y[2], z, r, r1, r2, r3, gains, ctrl, load, pm)
        u = min(u_max, max(-u_max, u_demand))
        z_held = z
        z += tc * (y[0] - r)
        while segment < n_bp and breakpoints[segment] <= t + tol:
            segment += 1
        k1 = _plant(t, y, u, base_load, lp, p)
        while True:
            # samples at t, the start of the interval or a stop inside it (one at its end
            # belongs to the next interval, which holds the next input)
            while next_sample < n_samples and next_sample * sample_time <= t + tol and t < t_next - tol:
                e = y[0] - r_samples[next_sample]
                sse += e * e
                if store:
                    for i in range(3):
                        samples_out[next_sample, i] = y[i]
                    samples_out[next_sample, 3] = z_held
                    controls_out[next_sample, 0] = u
                    controls_out[next_sample, 1] = u_demand
                    controls_out[next_sample, 2] = S
                next_sample += 1
            if next_sample >= n_samples:
                break  # the rest of the run is past the last sample
            if t >= t_next - tol:
                break
            stop, on_jump = t_next, False
            if next_sample * sample_time < stop - tol:
                stop = next_sample * sample_time
            if segment < n_bp and breakpoints[segment] < stop - tol:
                stop, on_jump = breakpoints[segment], True
            h_wanted = h  # the step the error control asked for, not one cut to reach ``stop``
            while True:
                last = t + h >= stop - tol
                h_step = stop - t if last else h
                n_steps += 1
                if n_steps > max_steps:
                    return math.inf, STEP_LIMIT, n_steps
                if h_step < 1e-14 * max(1.0, t):
                    return math.inf, STEP_UNDERFLOW, n_steps
                t_end = stop * (1.0 - _EPS) if (last and on_jump) else t + h_step
                y_new, k7, norm = _dopri_step(t, h_step, t_end, y, k1, u, base_load, lp, p, rtol, atol)
                fac = 10.0 if norm == math.inf else step_divisor(norm ** 0.2 / SAFETY)
                if norm <= 1.0:
                    h_wanted = min(h_step / fac, h_max) if not last else max(h_wanted, min(h_step / fac, h_max))
                    break
                h = h_step / max(fac, 1.0)
                h_wanted = h
            if abs(y_new[0]) > position_limit:
                return math.inf, DIVERGED, n_steps
            t = stop if last else t + h_step
            y = y_new
            if last and on_jump:
                segment += 1
                k1 = _plant(t, y, u, base_load, lp, p)  # the load past its jump
            else:
                k1 = k7
            h = h_wanted
        if next_sample >= n_samples:
            break
    if not math.isfinite(sse):
        return math.inf, DIVERGED, n_steps
    return sse, OK, n_steps
