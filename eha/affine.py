"""Exact steps where the closed loop is affine: the matrix exponential of an augmented state.

While the valve is within its limits, both laws divide their demand by the input gain g(x3)
of eq. (3) that the valve's flow multiplies it by, so x3' is affine in the states, and with it
the whole closed loop on either held branch of sat(S/phi) (eq. (1)-(3) with (6), (11), (13),
or the conventional law). That needs the law's square root to be the plant's: the same supply
pressure and valve, with Pa -+ x3 above the law's floor. The shaped square wave is the output
of w^3/(s + w)^3 driven by a constant between its edges, and the load is constant between its
breakpoints, so with the augmented state

    Y = (x1, x2, x3, z, r, r', r'', q, F_L, 1)     (q: the level the filter is driven to)

the loop is Y' = M Y, one M per branch of sat(S/phi), and Y(t + h) = expm(M h) Y(t) exactly.
:data:`eha.integrator.integrate_expm` (``solver.method: expm``) takes such steps on the
sample grid wherever the branches hold, and its RODAS and DOP853 steps elsewhere.

M comes from the closed loop's own right-hand side: affine there, its differences between
ten points are its columns, so the laws are not written a second time.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .branches import ABOVE, BELOW, INSIDE, branch_of, limiter_margin
from .closed_loop import closed_loop_rhs_at_inputs, inputs_at
from .controllers import input_gain
from .linalg import expm
from .load import SINE as SINE_LOAD
from .reference import SINE as SINE_REFERENCE

# The augmented state's layout.
X1, X2, X3, Z, R0, R1, R2, LEVEL, LOAD, ONE = range(10)
N_AUGMENTED = 10
# Rows of a model's observation matrix: S, S', D = u_d g, D', x3' as linear forms of Y.
S_ROW, DS_ROW, D_ROW, DD_ROW, DX3_ROW = range(5)
N_ROWS = 5

#: Longest exact step, s: the sample grid is refined to it, so that a switching point between
#: two checks is at most this far from one (RODAS takes 0.6 ms steps at the CSMC's optimum).
AFFINE_STEP = 1e-3
# An exact step is taken only while the cubic through its ends' values and slopes stays this
# far from every limit: VALVE_SLACK of u_max, LAYER_SLACK of phi, PRESSURE_SLACK of Pa,
# plus VARIATION_SLACK of the step's variation, the cubic's own error being a small fraction
# of it for any mode slower than 1/AFFINE_STEP.
VALVE_SLACK, LAYER_SLACK, PRESSURE_SLACK, VARIATION_SLACK = 1e-3, 1e-3, 1e-2, 2e-2
# Outcomes of an affine phase.
LEFT, FINISHED, DIVERGED = 0, 1, 2


@kernel(inline="always")
def affine_possible(p, pm, ref, lp):
    """Whether the loop is affine off the valve's limits: the law's square root is the plant's
    (the same supply pressure and valve), the reference a filtered square wave or step, the
    load piecewise constant."""
    return p[8] == pm[8] and p[9] == pm[9] and int(ref[0]) != SINE_REFERENCE and int(lp[0]) != SINE_LOAD


@kernel(inline="always")
def _cubic_range(v0, v1, d0, d1, h):
    """Smallest and largest value on [0, h] of the cubic with values v0, v1 and slopes d0, d1
    (per s) at its ends, and a bound of its variation there."""
    a = h * d0
    b = 3.0 * (v1 - v0) - 2.0 * a - h * d1
    c = 2.0 * (v0 - v1) + a + h * d1
    low, high = min(v0, v1), max(v0, v1)
    # interior extremes: roots of a + 2 b x + 3 c x^2 in (0, 1)
    if c != 0.0:
        disc = b * b - 3.0 * a * c
        if disc >= 0.0:
            root = math.sqrt(disc)
            for x in ((-b + root) / (3.0 * c), (-b - root) / (3.0 * c)):
                if 0.0 < x < 1.0:
                    value = v0 + x * (a + x * (b + x * c))
                    low, high = min(low, value), max(high, value)
    elif b != 0.0:
        x = -a / (2.0 * b)
        if 0.0 < x < 1.0:
            value = v0 + x * (a + x * b)
            low, high = min(low, value), max(high, value)
    return low, high, abs(v1 - v0) + h * (abs(d0) + abs(d1))


@kernel(inline="always")
def _within_limits(S_low, S_high, u_low, u_high, x3_low, x3_high, phi, u_max, layer, pm):
    """Whether S stays on ``layer``, u_d within the valve's limits and Pa -+ x3 positive, with
    their slacks, for ranges of the three."""
    if layer == ABOVE:
        layer_ok = S_low > phi * (1.0 + LAYER_SLACK)
    elif layer == BELOW:
        layer_ok = S_high < -phi * (1.0 + LAYER_SLACK)
    else:
        layer_ok = S_high < phi * (1.0 - LAYER_SLACK) and S_low > -phi * (1.0 - LAYER_SLACK)
    valve_ok = u_high < u_max * (1.0 - VALVE_SLACK) and u_low > -u_max * (1.0 - VALVE_SLACK)
    pressure_ok = pm[8] - x3_high > PRESSURE_SLACK * pm[8]
    if pm[9] != 0.0:
        pressure_ok = pressure_ok and pm[8] + x3_low > PRESSURE_SLACK * pm[8]
    return layer_ok and valve_ok and pressure_ok


@kernel(inline="always")
def in_affine_regime(S, u_demand, x3, phi, u_max, pm):
    """Whether a state with sliding variable S, valve demand u_demand (V) and load pressure x3
    (N/cm^2) is where the loop is affine, with the slacks of an exact step."""
    return _within_limits(S, S, u_demand, u_demand, x3, x3, phi, u_max, branch_of(S, phi), pm)


@kernel(inline="always")
def _to_augmented(gradient, value, base, w, row):
    """The linear form on Y of an affine function of (x1, x2, x3, z, r, r', r'', r''', F_L)
    with ``gradient`` and ``value`` at ``base``, r''' being the filter's
    w^3 (q - r) - 3 w^2 r' - 3 w r''."""
    constant = value
    for j in range(9):
        constant -= gradient[j] * base[j]
    for j in range(R2 + 1):
        row[j] = gradient[j]
    w2, w3 = w * w, w * w * w
    row[R0] -= w3 * gradient[7]
    row[R1] -= 3.0 * w2 * gradient[7]
    row[R2] -= 3.0 * w * gradient[7]
    row[LEVEL] = w3 * gradient[7]
    row[LOAD] = gradient[8]
    row[ONE] = constant


@kernel
def affine_model(y, r, r1, r2, r3, load, w, gains, ctrl, pm, p, u_max, layer, h, model, rows, propagator):
    """The affine loop on branch ``layer`` of sat(S/phi), from its right-hand side around the
    state ``y`` with the inputs there: M into ``model``, the observation rows into ``rows`` and
    expm(M h) into ``propagator``. False if any of them is not finite.

    The differences are of unit steps in each of x1 (cm), x2 (cm/s), x3 (N/cm^2), z (cm s),
    r, r', r'', r''' and F_L (N): exact for an affine map, and small against the pressure
    slack, so the square roots cancel at every point taken.
    """
    base = np.empty(9)
    for i in range(4):
        base[i] = y[i]
    base[4], base[5], base[6], base[7], base[8] = r, r1, r2, r3, load
    point = np.empty(9)
    out = np.empty(4)
    f_base = np.empty(4)
    gradients = np.empty((6, 9))  # x1', x2', x3', z', S, D = u_d g
    values = np.empty(6)
    for j in range(-1, 9):
        for i in range(9):
            point[i] = base[i]
        if j >= 0:
            point[j] += 1.0
        u_d, S = closed_loop_rhs_at_inputs(point[:4], point[4], point[5], point[6], point[7], point[8], gains,
                                           ctrl, pm, p, u_max, out, layer, INSIDE)
        g, _ = input_gain(point[2], u_d, pm, ctrl[3])
        if j < 0:
            for i in range(4):
                f_base[i] = out[i]
                values[i] = out[i]
            values[4], values[5] = S, u_d * g
        else:
            for i in range(4):
                gradients[i, j] = out[i] - f_base[i]
            gradients[4, j] = S - values[4]
            gradients[5, j] = u_d * g - values[5]
    model[:, :] = 0.0
    for i in range(4):
        _to_augmented(gradients[i], values[i], base, w, model[i])
    model[R0, R1] = 1.0
    model[R1, R2] = 1.0
    model[R2, R0], model[R2, R1], model[R2, R2], model[R2, LEVEL] = -w * w * w, -3.0 * w * w, -3.0 * w, w * w * w
    _to_augmented(gradients[4], values[4], base, w, rows[S_ROW])
    _to_augmented(gradients[5], values[5], base, w, rows[D_ROW])
    for j in range(N_AUGMENTED):
        ds = dd = 0.0
        for i in range(N_AUGMENTED):
            ds += rows[S_ROW, i] * model[i, j]
            dd += rows[D_ROW, i] * model[i, j]
        rows[DS_ROW, j] = ds
        rows[DD_ROW, j] = dd
        rows[DX3_ROW, j] = model[X3, j]
    for i in range(N_AUGMENTED):
        for j in range(N_AUGMENTED):
            if not math.isfinite(model[i, j]):
                return False
    return expm(model * h, propagator)


@kernel(inline="always")
def _level(r, r1, r2, r3, w):
    """The level q the filter w^3/(s + w)^3 is driven to, from its output's derivatives."""
    return r + (3.0 * r1 + (3.0 * r2 + r3 / w) / w) / w


@kernel(inline="always")
def augmented_state(y, r, r1, r2, r3, load, w, Y):
    """Y from the states, the reference and its derivatives, and the load."""
    for i in range(4):
        Y[i] = y[i]
    Y[R0], Y[R1], Y[R2] = r, r1, r2
    Y[LEVEL] = _level(r, r1, r2, r3, w)
    Y[LOAD] = load
    Y[ONE] = 1.0


@kernel(inline="always")
def _observe(Y, rows, pm, floor):
    """S, S', u_d, u_d', x3, x3' at the augmented state Y."""
    S = dS = D = dD = dx3 = 0.0
    for j in range(N_AUGMENTED):
        S += rows[S_ROW, j] * Y[j]
        dS += rows[DS_ROW, j] * Y[j]
        D += rows[D_ROW, j] * Y[j]
        dD += rows[DD_ROW, j] * Y[j]
        dx3 += rows[DX3_ROW, j] * Y[j]
    g, slope = input_gain(Y[X3], D, pm, floor)
    u_d = D / g
    return S, dS, u_d, dD / g - u_d * slope * dx3, Y[X3], dx3


@kernel
def affine_phase(Y, propagator, rows, grid, n_sub, h, next_sample, n_samples, r_samples, samples_out, sse,
                 breakpoints, segment, ref, base_load, lp, w, phi, u_max, layer, pm, floor, position_limit):
    """Exact steps of length ``h`` from the grid point ``grid`` (t = grid h, Y there) while the
    loop stays affine on branch ``layer``, scoring the samples (every ``n_sub``-th point).

    Returns
    -------
    grid, next_sample, sse, segment, steps, outcome
        Where it stopped (Y is the state there), the next sample to score, the SSE so far, the
        next breakpoint, the steps taken, and LEFT (a limit is near before the next point, or
        a breakpoint falls between two), FINISHED (all samples scored) or DIVERGED.
    """
    n_bp = breakpoints.shape[0]
    store = samples_out.shape[0] >= n_samples
    Y_new = np.empty(N_AUGMENTED)
    S0, dS0, u0, du0, p0, dp0 = _observe(Y, rows, pm, floor)
    steps = 0
    if not _within_limits(S0, S0, u0, u0, p0, p0, phi, u_max, layer, pm):
        return grid, next_sample, sse, segment, steps, LEFT
    while True:
        t_next = (grid + 1) * h
        at_breakpoint = False
        if segment < n_bp:
            tolerance = 1e-12 * max(1.0, t_next)
            if breakpoints[segment] < t_next - tolerance:
                return grid, next_sample, sse, segment, steps, LEFT
            at_breakpoint = breakpoints[segment] <= t_next + tolerance
        for i in range(LEVEL):
            acc = 0.0
            for j in range(N_AUGMENTED):
                acc += propagator[i, j] * Y[j]
            Y_new[i] = acc
        for i in range(LEVEL, N_AUGMENTED):
            Y_new[i] = Y[i]
        S1, dS1, u1, du1, p1, dp1 = _observe(Y_new, rows, pm, floor)
        S_low, S_high, S_var = _cubic_range(S0, S1, dS0, dS1, h)
        u_low, u_high, u_var = _cubic_range(u0, u1, du0, du1, h)
        p_low, p_high, p_var = _cubic_range(p0, p1, dp0, dp1, h)
        if not _within_limits(S_low - VARIATION_SLACK * S_var, S_high + VARIATION_SLACK * S_var,
                              u_low - VARIATION_SLACK * u_var, u_high + VARIATION_SLACK * u_var,
                              p_low - VARIATION_SLACK * p_var, p_high + VARIATION_SLACK * p_var,
                              phi, u_max, layer, pm):
            return grid, next_sample, sse, segment, steps, LEFT
        for i in range(N_AUGMENTED):
            Y[i] = Y_new[i]
        grid += 1
        steps += 1
        if not abs(Y[X1]) <= position_limit:
            return grid, next_sample, sse, segment, steps, DIVERGED
        if grid % n_sub == 0:
            e = Y[X1] - r_samples[next_sample]
            sse += e * e
            if store:
                for i in range(4):
                    samples_out[next_sample, i] = Y[i]
            next_sample += 1
            if next_sample >= n_samples:
                return grid, next_sample, sse, segment, steps, FINISHED
        S0, dS0, u0, du0, p0, dp0 = S1, dS1, u1, du1, p1, dp1
        if at_breakpoint:
            # the reference's level or the load jumps here (r''' with it): the same state on
            # the new inputs, which must be within the limits too
            segment += 1
            r, r1, r2, r3, load = inputs_at(t_next, ref, base_load, lp)
            Y[LEVEL] = _level(r, r1, r2, r3, w)
            Y[LOAD] = load
            S0, dS0, u0, du0, p0, dp0 = _observe(Y, rows, pm, floor)
            if not _within_limits(S0, S0, u0, u0, p0, p0, phi, u_max, layer, pm):
                return grid, next_sample, sse, segment, steps, LEFT
