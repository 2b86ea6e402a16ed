"""A compiled, L-stable Rosenbrock integrator (Hairer and Wanner's RODAS, order 4(3)).

The closed loop is stiff: inside the boundary layer the reaching law makes S decay at the rate
Q/phi + K, up to 1e6 1/s, while the tracking dynamics are a thousand times slower. An explicit
method would need steps below 1e-6 s; this linearly implicit method takes steps set by the
slow dynamics, about a thousand per 8 s run, with a finite-difference Jacobian of the 4 states.

Samples on the regular grid t_k = k Ts come from cubic Hermite interpolation between accepted
steps (third order, matching the embedded error estimate), so the step size is not tied to Ts.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .closed_loop import N_STATES, closed_loop_rhs

# RODAS coefficients (Hairer & Wanner, Solving ODEs II, Sec. VI.4; code RODAS, METH=1) in the
# formulation (I/(gamma h) - J) k_i = f(t + c_i h, y + sum a_ij k_j) + h d_i f_t + sum c_ij k_j / h.
GAMMA = 0.25
C2, C3, C4 = 0.386, 0.21, 0.63
D1, D2, D3, D4 = 0.25, -0.1043, 0.1035, -0.3620000000000023e-01
A21 = 0.1544e1
A31, A32 = 0.9466785280815826, 0.2557011698983284
A41, A42, A43 = 0.3314825187068521e1, 0.2896124015972201e1, 0.9986419139977817
A51, A52, A53, A54 = 0.1221224509226641e1, 0.6019134481288629e1, 0.1253708332932087e2, -0.6878860361058950
C21 = -0.56688e1
C31, C32 = -0.2430093356833875e1, -0.2063599157091915
C41, C42, C43 = -0.1073529058151375, -0.9594562251023355e1, -0.2047028614809616e2
C51, C52, C53, C54 = 0.7496443313967647e1, -0.1024680431464352e2, -0.3399990352819905e2, 0.1170890893206160e2
C61, C62, C63, C64, C65 = (0.8083246795921522e1, -0.7981132988064893e1, -0.3152159432874371e2,
                           0.1631930543123136e2, -0.6058818238834054e1)

# Status codes of a run.
OK, DIVERGED, STEP_LIMIT, STEP_UNDERFLOW = 0, 1, 2, 3
STATUS_NAMES = {OK: "ok", DIVERGED: "diverged", STEP_LIMIT: "step limit", STEP_UNDERFLOW: "step underflow"}

# Finite-difference increments are at least sqrt(eps) times these state scales, so that a state
# at rest does not get an increment lost in the rounding of a large derivative.
_FD_FLOOR = np.array([1e-2, 1e-1, 1.0, 1e-4])
_SQRT_EPS = math.sqrt(np.finfo(np.float64).eps)


@njit(cache=True)
def _lu_factor(a, piv):
    """In-place LU with partial pivoting of a small dense matrix; False if singular."""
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
        for row in range(col + 1, n):
            a[row, col] /= a[col, col]
            factor = a[row, col]
            for j in range(col + 1, n):
                a[row, j] -= factor * a[col, j]
    return True


@njit(cache=True)
def _lu_solve(a, piv, b):
    """Solve in place with the factors of :func:`_lu_factor`."""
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
        b[i] /= a[i, i]


@njit(cache=True)
def integrate(gains, ctrl, p, ref, load, u_max, duration, sample_time, r_samples, breakpoints,
              rtol, atol, h_max, max_steps, position_limit, samples_out):
    """Integrate the closed loop from rest over [0, duration] and score it.

    Parameters
    ----------
    gains, ctrl, p, ref : ndarray
        Packed gains (c1, c2, Q, K), controller settings, plant parameters and reference.
    load : float
        Load force F_L, N.
    u_max : float
        Valve input limit, V (``inf`` for none).
    duration, sample_time : float
        Run length T and sampling period Ts, s; samples t_k = k Ts for k = 0 .. round(T/Ts) - 1.
    r_samples : ndarray
        The reference at the samples, cm (the same for every gain set of a batch).
    breakpoints : ndarray
        Times where the reference's third derivative jumps, s; steps end exactly there.
    rtol : float
        Relative tolerance of the local error.
    atol : ndarray
        Absolute tolerance per state.
    h_max : float
        Largest step, s.
    max_steps : int
        Step budget (accepted plus rejected); exceeding it ends the run as STEP_LIMIT.
    position_limit : float
        |x1| beyond this, cm, counts as divergence.
    samples_out : ndarray
        (n_samples, 4) buffer for the state at the sample times, or a (0, 4) array to skip.

    Returns
    -------
    sse : float
        Sum over the samples of (x1 - r)^2, cm^2, eq. (24); ``inf`` unless the status is OK.
    status : int
        OK, DIVERGED, STEP_LIMIT or STEP_UNDERFLOW.
    n_steps : int
        Steps attempted.
    """
    n = N_STATES
    n_samples = int(round(duration / sample_time))
    store = samples_out.shape[0] >= n_samples
    y = np.zeros(n)
    y_new = np.empty(n)
    y_stage = np.empty(n)
    f0 = np.empty(n)
    f1 = np.empty(n)
    f_stage = np.empty(n)
    ft = np.empty(n)
    jac = np.empty((n, n))
    w = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    k5 = np.empty(n)
    err = np.empty(n)
    dy = np.empty(n)

    t = 0.0
    closed_loop_rhs(t, y, gains, ctrl, p, ref, load, u_max, f0)
    sse = 0.0
    if store:
        for i in range(n):
            samples_out[0, i] = y[i]
    sse += (y[0] - r_samples[0]) ** 2
    next_sample = 1

    n_steps = 0
    h = min(1e-5, h_max)
    n_bp = breakpoints.shape[0]
    segment = 0
    # index of the next breakpoint strictly after t
    while segment < n_bp and breakpoints[segment] <= t:
        segment += 1

    while t < duration and next_sample < n_samples:
        t_stop = breakpoints[segment] if segment < n_bp else duration
        if t_stop > duration:
            t_stop = duration
        last = False
        if t + h >= t_stop - 1e-12 * max(1.0, t_stop):
            h = t_stop - t
            last = True

        # Jacobian by forward differences, and the time derivative for the non-autonomous terms.
        for j in range(n):
            saved = y[j]
            delta = _SQRT_EPS * max(abs(saved), _FD_FLOOR[j])
            y[j] = saved + delta
            closed_loop_rhs(t, y, gains, ctrl, p, ref, load, u_max, f_stage)
            y[j] = saved
            for i in range(n):
                jac[i, j] = (f_stage[i] - f0[i]) / delta
        dt = _SQRT_EPS * max(t, 1e-3)
        closed_loop_rhs(t + dt, y, gains, ctrl, p, ref, load, u_max, f_stage)
        for i in range(n):
            ft[i] = (f_stage[i] - f0[i]) / dt

        while True:
            n_steps += 1
            if n_steps > max_steps:
                return math.inf, STEP_LIMIT, n_steps
            if h < 1e-14 * max(1.0, t):
                return math.inf, STEP_UNDERFLOW, n_steps
            inv_gh = 1.0 / (GAMMA * h)
            for i in range(n):
                for j in range(n):
                    w[i, j] = -jac[i, j]
                w[i, i] += inv_gh
            if not _lu_factor(w, piv):
                return math.inf, DIVERGED, n_steps

            for i in range(n):
                k1[i] = f0[i] + h * D1 * ft[i]
            _lu_solve(w, piv, k1)

            for i in range(n):
                y_stage[i] = y[i] + A21 * k1[i]
            closed_loop_rhs(t + C2 * h, y_stage, gains, ctrl, p, ref, load, u_max, f_stage)
            for i in range(n):
                k2[i] = f_stage[i] + h * D2 * ft[i] + C21 * k1[i] / h
            _lu_solve(w, piv, k2)

            for i in range(n):
                y_stage[i] = y[i] + A31 * k1[i] + A32 * k2[i]
            closed_loop_rhs(t + C3 * h, y_stage, gains, ctrl, p, ref, load, u_max, f_stage)
            for i in range(n):
                k3[i] = f_stage[i] + h * D3 * ft[i] + (C31 * k1[i] + C32 * k2[i]) / h
            _lu_solve(w, piv, k3)

            for i in range(n):
                y_stage[i] = y[i] + A41 * k1[i] + A42 * k2[i] + A43 * k3[i]
            closed_loop_rhs(t + C4 * h, y_stage, gains, ctrl, p, ref, load, u_max, f_stage)
            for i in range(n):
                k4[i] = f_stage[i] + h * D4 * ft[i] + (C41 * k1[i] + C42 * k2[i] + C43 * k3[i]) / h
            _lu_solve(w, piv, k4)

            for i in range(n):
                dy[i] = A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]
                y_stage[i] = y[i] + dy[i]
            closed_loop_rhs(t + h, y_stage, gains, ctrl, p, ref, load, u_max, f_stage)
            for i in range(n):
                k5[i] = f_stage[i] + (C51 * k1[i] + C52 * k2[i] + C53 * k3[i] + C54 * k4[i]) / h
            _lu_solve(w, piv, k5)

            for i in range(n):
                dy[i] += k5[i]
                y_stage[i] = y[i] + dy[i]
            closed_loop_rhs(t + h, y_stage, gains, ctrl, p, ref, load, u_max, f_stage)
            for i in range(n):
                err[i] = f_stage[i] + (C61 * k1[i] + C62 * k2[i] + C63 * k3[i] + C64 * k4[i] + C65 * k5[i]) / h
            _lu_solve(w, piv, err)

            norm = 0.0
            finite = True
            for i in range(n):
                y_new[i] = y[i] + dy[i] + err[i]
                if not math.isfinite(y_new[i]):
                    finite = False
                scale = atol[i] + rtol * max(abs(y[i]), abs(y_new[i]))
                norm += (err[i] / scale) ** 2
            norm = math.sqrt(norm / n)
            if not finite or not math.isfinite(norm):
                # a non-finite trial step is rejected like a large error; divergence shows up as
                # the step shrinking to underflow or the position passing its limit.
                h *= 0.1
                last = False
                continue
            if norm <= 1.0:
                break
            h *= max(0.2, 0.9 * norm ** -0.25)
            last = False

        t_new = t_stop if last else t + h
        closed_loop_rhs(t_new, y_new, gains, ctrl, p, ref, load, u_max, f1)
        if abs(y_new[0]) > position_limit:
            return math.inf, DIVERGED, n_steps

        # Samples in (t, t_new]: cubic Hermite between (y, f0) and (y_new, f1).
        h_step = t_new - t
        while next_sample < n_samples:
            ts = next_sample * sample_time
            if ts > t_new + 1e-12 * max(1.0, t_new):
                break
            theta = (ts - t) / h_step
            if theta > 1.0:
                theta = 1.0
            x1 = _hermite(theta, h_step, y[0], y_new[0], f0[0], f1[0])
            if store:
                samples_out[next_sample, 0] = x1
                for i in range(1, n):
                    samples_out[next_sample, i] = _hermite(theta, h_step, y[i], y_new[i], f0[i], f1[i])
            e = x1 - r_samples[next_sample]
            sse += e * e
            next_sample += 1

        for i in range(n):
            y[i] = y_new[i]
            f0[i] = f1[i]
        t = t_new
        if last:
            segment += 1
        growth = 6.0 if norm == 0.0 else min(6.0, max(0.2, 0.9 * norm ** -0.25))
        h = min(h_step * growth, h_max)
        if last:
            # the reference's third derivative jumps at a breakpoint: restart with a small step.
            h = min(h, 1e-4)

    if not math.isfinite(sse):
        return math.inf, DIVERGED, n_steps
    return sse, OK, n_steps


@njit(cache=True, inline="always")
def _hermite(theta, h, y0, y1, f0, f1):
    return ((1.0 - theta) * y0 + theta * y1
            + theta * (theta - 1.0) * ((1.0 - 2.0 * theta) * (y1 - y0) + (theta - 1.0) * h * f0 + theta * h * f1))
