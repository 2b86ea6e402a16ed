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
from .branches import ABOVE, BELOW, INSIDE, branch_of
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
# far from every limit: |u_d| below (1 - VALVE_SLACK) u_max, S LAYER_SLACK phi off the layer's
# edges, Pa -+ x3 above PRESSURE_SLACK Pa (and twice the law's floor), each by VARIATION_SLACK
# of the step's variation too: the cubic's own error is a small fraction of it for any mode
# slower than 1/AFFINE_STEP.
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
def _stays_positive(m0, m1, d0, d1, h):
    """Whether the cubic with values m0, m1 and slopes d0, d1 (per s) at the ends of a step of
    ``h`` s stays above VARIATION_SLACK of its variation there."""
    variation = abs(m1 - m0) + h * (abs(d0) + abs(d1))
    if min(m0, m1) > 6.0 * variation:
        return True  # the cubic moves less than 5 variations from its ends
    if not (m0 > 0.0 and m1 > 0.0):
        return False
    # p(x) = m0 + a x + b x^2 + c x^3 on [0, 1]; its interior minima are roots of p'
    a = h * d0
    b = 3.0 * (m1 - m0) - 2.0 * a - h * d1
    c = 2.0 * (m0 - m1) + a + h * d1
    low = min(m0, m1)
    if c != 0.0:
        disc = b * b - 3.0 * a * c
        if disc >= 0.0:
            root = math.sqrt(disc)
            for x in ((-b + root) / (3.0 * c), (-b - root) / (3.0 * c)):
                if 0.0 < x < 1.0:
                    low = min(low, m0 + x * (a + x * (b + x * c)))
    elif b != 0.0:
        x = -a / (2.0 * b)
        if 0.0 < x < 1.0:
            low = min(low, m0 + x * (a + x * b))
    return low > VARIATION_SLACK * variation


# a margin that does not apply
_FAR = 1e300


@kernel(inline="always")
def _pressure_reserve(pm, floor):
    """The largest |x3| of an exact step, N/cm^2: Pa less PRESSURE_SLACK of it, or twice the
    law's floor of Pa -+ x3 if that is more (below the floor the square roots do not cancel)."""
    return pm[8] - max(PRESSURE_SLACK * pm[8], 2.0 * floor)


@kernel(inline="always")
def _margins(S, dS, D, dD, x3, dx3, valve_form, phi, u_max, layer, pm, floor):
    """The distances to the limits of the affine loop (> 0 within them) and their rates:
    S to its branch's edges (two inside the layer), the valve's U^2 g^2 - D^2 with g^2 affine
    in x3 (``valve_form``: for D >= 0 and D < 0), and Pa -+ x3 to its reserve."""
    if layer == ABOVE:
        layer_a, rate_a, layer_b, rate_b = S - phi * (1.0 + LAYER_SLACK), dS, _FAR, 0.0
    elif layer == BELOW:
        layer_a, rate_a, layer_b, rate_b = -S - phi * (1.0 + LAYER_SLACK), -dS, _FAR, 0.0
    else:
        layer_a, rate_a = phi * (1.0 - LAYER_SLACK) - S, -dS
        layer_b, rate_b = S + phi * (1.0 - LAYER_SLACK), dS
    symmetric = pm[9] != 0.0
    valve, valve_rate = _FAR, 0.0
    if u_max < math.inf:
        U2 = (u_max * (1.0 - VALVE_SLACK)) ** 2
        side = 2 if (symmetric and D < 0.0) else 0
        valve = U2 * (valve_form[side] + valve_form[side + 1] * x3) - D * D
        valve_rate = U2 * valve_form[side + 1] * dx3 - 2.0 * D * dD
    reserve = _pressure_reserve(pm, floor)
    pressure_b, pressure_rate_b = (reserve + x3, dx3) if symmetric else (_FAR, 0.0)
    return layer_a, rate_a, layer_b, rate_b, valve, valve_rate, reserve - x3, -dx3, pressure_b, pressure_rate_b


@kernel(inline="always")
def _margins_positive(m):
    return m[0] > 0.0 and m[2] > 0.0 and m[4] > 0.0 and m[6] > 0.0 and m[8] > 0.0


@kernel(inline="always")
def _margins_stay_positive(m0, m1, h):
    return (_stays_positive(m0[0], m1[0], m0[1], m1[1], h) and _stays_positive(m0[2], m1[2], m0[3], m1[3], h)
            and _stays_positive(m0[4], m1[4], m0[5], m1[5], h) and _stays_positive(m0[6], m1[6], m0[7], m1[7], h)
            and _stays_positive(m0[8], m1[8], m0[9], m1[9], h))


@kernel(inline="always")
def in_affine_regime(S, u_demand, x3, phi, u_max, pm, floor):
    """Whether a state with sliding variable S, valve demand u_demand (V) and load pressure x3
    (N/cm^2) is where the loop is affine, with the slacks of an exact step."""
    layer = branch_of(S, phi)
    if layer == ABOVE:
        layer_ok = S > phi * (1.0 + LAYER_SLACK)
    elif layer == BELOW:
        layer_ok = S < -phi * (1.0 + LAYER_SLACK)
    else:
        layer_ok = abs(S) < phi * (1.0 - LAYER_SLACK)
    reserve = _pressure_reserve(pm, floor)
    pressure_ok = x3 < reserve and (pm[9] == 0.0 or x3 > -reserve)
    return layer_ok and abs(u_demand) < u_max * (1.0 - VALVE_SLACK) and pressure_ok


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
def affine_model(y, r, r1, r2, r3, load, w, gains, ctrl, pm, p, u_max, layer, h, model, rows, valve_form,
                 propagator):
    """The affine loop on branch ``layer`` of sat(S/phi), from its right-hand side around the
    state ``y`` with the inputs there: M into ``model``, the observation rows into ``rows``,
    g^2 = a + b x3 as (a, b) for D >= 0 and for D < 0 into ``valve_form``, and expm(M h) into
    ``propagator``. False if any of them is not finite.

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
                values[i] = out[i]
            values[4], values[5] = S, u_d * g
        else:
            for i in range(4):
                gradients[i, j] = out[i] - values[i]
            gradients[4, j] = S - values[4]
            gradients[5, j] = u_d * g - values[5]
    for i in range(N_AUGMENTED):
        for j in range(N_AUGMENTED):
            model[i, j] = 0.0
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
    for side, sign in ((0, 1.0), (2, -1.0)):
        g, slope = input_gain(y[2], sign, pm, ctrl[3])
        valve_form[side + 1] = 2.0 * g * g * slope
        valve_form[side] = g * g - valve_form[side + 1] * y[2]
    for i in range(N_AUGMENTED):
        for j in range(N_AUGMENTED):
            if not math.isfinite(model[i, j]):
                return False
    scaled = np.empty((N_AUGMENTED, N_AUGMENTED))
    for i in range(N_AUGMENTED):
        for j in range(N_AUGMENTED):
            scaled[i, j] = model[i, j] * h
    return expm(scaled, propagator)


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
def _drives(propagator, rows, Y, drive, observed_drive):
    """The parts of a step and of the observations that come from the level, the load and the
    constant, which hold between breakpoints."""
    for i in range(LEVEL):
        acc = 0.0
        for j in range(LEVEL, N_AUGMENTED):
            acc += propagator[i, j] * Y[j]
        drive[i] = acc
    for i in range(N_ROWS):
        acc = 0.0
        for j in range(LEVEL, N_AUGMENTED):
            acc += rows[i, j] * Y[j]
        observed_drive[i] = acc


@kernel(inline="always")
def _observed_margins(Y, rows, observed_drive, valve_form, phi, u_max, layer, pm, floor):
    """:func:`_margins` at the augmented state Y."""
    S, dS, D, dD, dx3 = (observed_drive[S_ROW], observed_drive[DS_ROW], observed_drive[D_ROW],
                         observed_drive[DD_ROW], observed_drive[DX3_ROW])
    for j in range(LEVEL):
        S += rows[S_ROW, j] * Y[j]
        dS += rows[DS_ROW, j] * Y[j]
        D += rows[D_ROW, j] * Y[j]
        dD += rows[DD_ROW, j] * Y[j]
        dx3 += rows[DX3_ROW, j] * Y[j]
    return _margins(S, dS, D, dD, Y[X3], dx3, valve_form, phi, u_max, layer, pm, floor)


@kernel
def affine_phase(Y, propagator, rows, valve_form, grid, n_sub, h, next_sample, n_samples, r_samples, samples_out,
                 sse, breakpoints, segment, ref, base_load, lp, w, phi, u_max, layer, pm, floor, position_limit):
    """Exact steps of length ``h`` from the grid point ``grid`` (t = grid h, Y there) while the
    loop stays affine on branch ``layer``, scoring the samples (every ``n_sub``-th point).

    Returns
    -------
    grid, next_sample, sse, segment, steps, outcome
        Where it stopped (Y is the state there), the next sample to score, the SSE so far, the
        next breakpoint, the steps taken, and LEFT (a limit is near before the next point, or
        a breakpoint falls between two), FINISHED (all samples scored) or DIVERGED.
    """
    if next_sample >= n_samples:
        # the numerical steps scored the last sample on the grid point they aimed at: there is
        # no sample left to step to (r_samples and samples_out end here)
        return grid, next_sample, sse, segment, 0, FINISHED
    n_bp = breakpoints.shape[0]
    store = samples_out.shape[0] >= n_samples
    Y_new = np.empty(N_AUGMENTED)
    drive = np.empty(LEVEL)
    observed_drive = np.empty(N_ROWS)
    _drives(propagator, rows, Y, drive, observed_drive)
    m0 = _observed_margins(Y, rows, observed_drive, valve_form, phi, u_max, layer, pm, floor)
    steps = 0
    to_sample = n_sub - grid % n_sub  # grid steps to the next sample
    if not _margins_positive(m0):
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
            acc = drive[i]
            for j in range(LEVEL):
                acc += propagator[i, j] * Y[j]
            Y_new[i] = acc
        for i in range(LEVEL, N_AUGMENTED):
            Y_new[i] = Y[i]
        m1 = _observed_margins(Y_new, rows, observed_drive, valve_form, phi, u_max, layer, pm, floor)
        if not _margins_stay_positive(m0, m1, h):
            return grid, next_sample, sse, segment, steps, LEFT
        for i in range(N_AUGMENTED):
            Y[i] = Y_new[i]
        grid += 1
        steps += 1
        if not abs(Y[X1]) <= position_limit:
            return grid, next_sample, sse, segment, steps, DIVERGED
        to_sample -= 1
        if to_sample == 0:
            to_sample = n_sub
            e = Y[X1] - r_samples[next_sample]
            sse += e * e
            if store:
                for i in range(4):
                    samples_out[next_sample, i] = Y[i]
            next_sample += 1
            if next_sample >= n_samples:
                return grid, next_sample, sse, segment, steps, FINISHED
        m0 = m1
        if at_breakpoint:
            # the reference's level or the load jumps here (and the reference's third
            # derivative with it): the same state on the new inputs, within the limits too
            segment += 1
            r, r1, r2, r3, load = inputs_at(t_next, ref, base_load, lp)
            Y[LEVEL] = _level(r, r1, r2, r3, w)
            Y[LOAD] = load
            _drives(propagator, rows, Y, drive, observed_drive)
            m0 = _observed_margins(Y, rows, observed_drive, valve_form, phi, u_max, layer, pm, floor)
            if not _margins_positive(m0):
                return grid, next_sample, sse, segment, steps, LEFT
