"""A compiled, L-stable Rosenbrock integrator (Hairer and Wanner's RODAS, order 4(3)).

The closed loop is stiff: inside the boundary layer the reaching law makes S decay at the rate
Q/phi + K, up to 1e6 1/s, while the tracking dynamics are a thousand times slower. An explicit
method would need steps below 1e-6 s; this linearly implicit method takes steps set by the
slow dynamics, with a finite-difference Jacobian of the 4 states.

It is also non-smooth: sat(S/phi) and the valve limit |u| <= u_max have kinks, and after the
load step at t = 0 (or, for poor gains, for the whole run) the valve bangs between its limits.
A fourth-order step across a kink is neither accurate nor is its error estimate, so each step
holds both branches fixed (the right-hand side it integrates is then smooth, see
eha/branches.py), and a step that leaves them, at its end or at an inner stage, is shortened by
secant steps on the switching function, evaluated on the step's own solution, until it ends
just before the switching point; the next step starts on the branches past it. The third kink,
max(Pa - x3, 0) when the load pressure reaches the supply pressure, has an unbounded slope
that no held branch continues; only poor gains reach it, and the error control handles it. Steps also end exactly on the
reference's breakpoints, where r''' jumps, and on the load's.

Samples on the regular grid t_k = k Ts come from cubic Hermite interpolation between accepted
steps (third order, matching the embedded error estimate), so the step size is not tied to Ts.

``integrate_auto`` (``solver.method: auto``) is the same loop that may take Dormand and
Prince's explicit DOP853 steps (eha/dop853.py) where S is outside the boundary layer, with its
dense output at the samples; see :func:`integrate`. ``integrate_expm`` (``solver.method:
expm``) is ``integrate_auto`` that hands over to exact steps on the sample grid wherever the
loop is affine (eha/affine.py): its numerical steps aim at the next grid point once the state is
within the affine stretch's margins, and take over again from the last grid point before a limit.
"""

from __future__ import annotations

import math

import numpy as np

from . import affine as aff
from . import dop853 as dop
from ._jit import kernel, kernel_variant
from .branches import ABOVE, BELOW, FREE, branch_of, limiter_margin
from .closed_loop import N_STATES, closed_loop_rhs_at_inputs, inputs_at
from .controllers import setting_values
from .linalg import lu_factor as _lu_factor, lu_solve as _lu_solve
from .plant import parameter_values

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
# The same by stage, for the loop over the stages: row s holds stage s + 1's c, d, a_sj and
# c_sj (as _G, C being the times). The last stage adds k5 to stage 5's state (no a row).
N_STAGES, N_INNER = 6, 4
_C = np.array([0.0, C2, C3, C4, 1.0, 1.0])
_D = np.array([D1, D2, D3, D4, 0.0, 0.0])
_A = np.array([[0.0, 0.0, 0.0, 0.0, 0.0],
               [A21, 0.0, 0.0, 0.0, 0.0],
               [A31, A32, 0.0, 0.0, 0.0],
               [A41, A42, A43, 0.0, 0.0],
               [A51, A52, A53, A54, 0.0],
               [0.0, 0.0, 0.0, 0.0, 0.0]])
_G = np.array([[0.0, 0.0, 0.0, 0.0, 0.0],
               [C21, 0.0, 0.0, 0.0, 0.0],
               [C31, C32, 0.0, 0.0, 0.0],
               [C41, C42, C43, 0.0, 0.0],
               [C51, C52, C53, C54, 0.0],
               [C61, C62, C63, C64, C65]])

# Step size control: growth and shrink limits per step, safety factor, first step and the
# first step after a breakpoint, s.
FAC_GROW, FAC_SHRINK, SAFETY = 6.0, 0.2, 0.9
H_START, H_RESTART = 1e-5, 1e-4
# A step is shortened to this fraction of the way to its switching point (secant estimate),
# so that it ends on its own branches; a switching point closer to the step's start than
# SWITCH_AT_START of the step counts as the start (the error of that is second order in it);
# after MAX_SECANTS shortenings a step is taken on the free branches, under error control.
SECANT_TARGET, SWITCH_AT_START, MAX_SECANTS = 0.999, 1e-3, 8
_EPS = np.finfo(np.float64).eps

# solver.method auto: a DOP853 step costs about 1.7 RODAS steps (16 right-hand sides with the
# dense output against 11 and an LU), so DOP853 is kept where its steps are at least twice as
# long as RODAS's: judged from its TRIAL_STEPS-th step on; a trial lost is retried after
# TRIAL_BACKOFF RODAS steps, doubling up to TRIAL_BACKOFF_MAX after each loss; a trial won
# hands back to RODAS for TRIAL_STEPS steps after EXPLICIT_RUN steps, to compare again.
# A DOP853 step aimed at a switching point hands over to the branches past it only when it
# ends within AIM_TOLERANCE of the limit (relative to it).
AIM_TOLERANCE = 1e-6
EXPLICIT_GAIN, TRIAL_STEPS, EXPLICIT_RUN, TRIAL_BACKOFF, TRIAL_BACKOFF_MAX = 2.0, 3, 48, 8, 1024
# False in :func:`integrate`, True in :func:`integrate_auto`: numba drops the branches this
# constant decides before typing, so the RODAS-only kernel does not compile DOP853's code (13 s)
_AUTO = False
# True in :func:`integrate_expm` only (with _AUTO): exact steps where the loop is affine
_EXPM = False
# solver.method expm: after an affine phase that ended within AFFINE_SHORT exact steps, the
# numerical steps go on for twice as many grid steps as the last time before the next try
# (from AFFINE_HOLD up to AFFINE_HOLD_MAX), so that a loop grazing a limit does not flip back
# and forth at every step.
AFFINE_SHORT, AFFINE_HOLD, AFFINE_HOLD_MAX = 4, 2, 1024

# Status codes of a run.
OK, DIVERGED, STEP_LIMIT, STEP_UNDERFLOW = 0, 1, 2, 3
STATUS_NAMES = {OK: "ok", DIVERGED: "diverged", STEP_LIMIT: "step limit", STEP_UNDERFLOW: "step underflow"}

# Finite-difference increments are at least sqrt(eps) times these state scales, so that a state
# at rest does not get an increment lost in the rounding of a large derivative.
_FD_FLOOR = np.array([1e-2, 1e-1, 1.0, 1e-4])
_SQRT_EPS = math.sqrt(_EPS)


@kernel(inline="always")
def step_divisor(ratio):
    """h_old / h_new of the step-size control from its raw ratio, within [1/FAC_GROW,
    1/FAC_SHRINK] (a step grows at most FAC_GROW-fold, shrinks at most to FAC_SHRINK)."""
    return max(1.0 / FAC_GROW, min(1.0 / FAC_SHRINK, ratio))


@kernel(inline="always")
def _retry_length(h, norm, exponent):
    """The next attempt's length after a step of length ``h`` rejected with the scaled error
    ``norm``, by the controller's ``exponent`` (Hairer and Wanner's: 1/4 for RODAS, 1/8 for
    DOP853); a non-finite step shrinks tenfold."""
    return h / (step_divisor(norm ** exponent / SAFETY) if norm < math.inf else 10.0)


@kernel(inline="always")
def _hermite(theta, h, y0, y1, f0, f1):
    return ((1.0 - theta) * y0 + theta * y1
            + theta * (theta - 1.0) * ((1.0 - 2.0 * theta) * (y1 - y0) + (theta - 1.0) * h * f0 + theta * h * f1))


@kernel(inline="always")
def _margin(S, u_demand, phi, u_max, layer, valve):
    """The smaller distance to a switching point of the held branches (> 0: on both)."""
    return min(limiter_margin(S, phi, layer), limiter_margin(u_demand, u_max, valve))


@kernel(inline="always")
def _jacobian(t, y, f0, r, r1, r2, r3, F, gains, ctrl, pm, p, ref, base_load, lp, u_max, layer, valve, jac,
              ft, f_work):
    """df/dy by forward differences and the partial df/dt (through the reference), on the
    held branches; f0 is the right-hand side at (t, y) on them, r..r3 the reference at t."""
    n = y.shape[0]
    for j in range(n):
        saved = y[j]
        delta = _SQRT_EPS * max(abs(saved), _FD_FLOOR[j])
        y[j] = saved + delta
        closed_loop_rhs_at_inputs(y, r, r1, r2, r3, F, gains, ctrl, pm, p, u_max, f_work, layer, valve)
        y[j] = saved
        for i in range(n):
            jac[i, j] = (f_work[i] - f0[i]) / delta
    dt = _SQRT_EPS * max(t, 1e-3)
    r, r1, r2, r3, F = inputs_at(t + dt, ref, base_load, lp)
    closed_loop_rhs_at_inputs(y, r, r1, r2, r3, F, gains, ctrl, pm, p, u_max, f_work, layer, valve)
    for i in range(n):
        ft[i] = (f_work[i] - f0[i]) / dt


@kernel(inline="always")
def _rodas_step(t, h, y, f0, jac, ft, r_end, gains, ctrl, pm, p, ref, base_load, lp, u_max, layer, valve,
                rtol, atol, w, piv, k, y_new):
    """One RODAS step of size h from (t, y) on the held branches, into ``y_new``.

    ``r_end`` is the reference (r, r', r'', r''') and the load for the last stages, at t + h or just below
    a breakpoint; ``k`` is an (8, n) work array.

    The stages after the first run in one loop over the tableau, so that the closed loop is
    inlined once for all of them rather than once per stage (compile time); every sum keeps
    the order of its terms, so the arithmetic is that of the stages written out.

    Returns
    -------
    norm : float
        Scaled local error estimate; ``inf`` if the step is not finite or W is singular.
    margin, c : float
        The smallest margin of the inner stages to a switching point, and that stage's c.
    """
    n = y.shape[0]
    y_stage, f_stage = k[6], k[7]
    inv_gh = 1.0 / (GAMMA * h)
    for i in range(n):
        for j in range(n):
            w[i, j] = -jac[i, j]
        w[i, i] += inv_gh
    if not _lu_factor(w, piv):
        return math.inf, math.inf, 1.0
    margin, c_min = math.inf, 1.0

    k1 = k[0]
    for i in range(n):
        k1[i] = f0[i] + h * D1 * ft[i]
    _lu_solve(w, piv, k1)

    for s in range(1, N_STAGES):
        # stages 2-4 are at t + c h and checked against the switching points; stages 5 and 6
        # share the time t + h (and the reference there) and build the solution
        inner = s < N_INNER
        if s < N_STAGES - 1:
            for i in range(n):
                acc = y[i]
                for j in range(s):
                    acc += _A[s, j] * k[j, i]
                y_stage[i] = acc
        else:
            for i in range(n):
                y_stage[i] += k[s - 1, i]
        if inner:
            r, r1, r2, r3, F = inputs_at(t + _C[s] * h, ref, base_load, lp)
        else:
            r, r1, r2, r3, F = r_end
        u_d, S = closed_loop_rhs_at_inputs(y_stage, r, r1, r2, r3, F, gains, ctrl, pm, p, u_max, f_stage,
                                              layer, valve)
        if inner:
            stage_margin = _margin(S, u_d, ctrl[2], u_max, layer, valve)
            if stage_margin < margin:
                margin, c_min = stage_margin, _C[s]
            hd = h * _D[s]
            for i in range(n):
                acc = _G[s, 0] * k[0, i]
                for j in range(1, s):
                    acc += _G[s, j] * k[j, i]
                k[s, i] = f_stage[i] + hd * ft[i] + acc / h
        else:
            for i in range(n):
                acc = _G[s, 0] * k[0, i]
                for j in range(1, s):
                    acc += _G[s, j] * k[j, i]
                k[s, i] = f_stage[i] + acc / h
        _lu_solve(w, piv, k[s])

    err = k[N_STAGES - 1]
    norm = 0.0
    for i in range(n):
        y_new[i] = y_stage[i] + err[i]  # stiffly accurate: the embedded error is the last correction
        if not math.isfinite(y_new[i]):
            return math.inf, margin, c_min
        scale = atol[i] + rtol * max(abs(y[i]), abs(y_new[i]))
        norm += (err[i] / scale) ** 2
    norm = math.sqrt(norm / n)
    return (norm if math.isfinite(norm) else math.inf), margin, c_min


# DOP853's tableau as module constants of the kernels (numba freezes global arrays).
_DOP_A, _DOP_B, _DOP_C, _DOP_D = dop.A, dop.B, dop.C, dop.D
_DOP_E3, _DOP_E5 = dop.E3, dop.E5
_DOP_STAGES, _DOP_EXTENDED = dop.N_STAGES, dop.N_EXTENDED


@kernel
def _explicit_stages(first, last, t, h, y, k, y_stage, f_stage, r_end, gains, ctrl, pm, p, ref, base_load, lp,
                     u_max, layer, valve):
    """DOP853's stages ``first`` .. ``last - 1`` (0-based) from (t, y) on the held branches,
    into the rows of ``k`` (k[0] = f(t, y), and for the dense output's stages k[12] = f at the
    step's end, are the caller's). A stage at c = 1 takes its inputs from ``r_end``.

    Not inlined: the closed loop is inlined here once, for the step's stages and the dense
    output's, and a call costs little against eleven stages.

    Returns
    -------
    margin, c : float
        The smallest margin of the stages with c < 1 to a switching point, and that stage's c.
    """
    n = y.shape[0]
    margin, c_min = math.inf, 1.0
    for s in range(first, last):
        for i in range(n):
            acc = 0.0
            for j in range(s):
                acc += _DOP_A[s, j] * k[j, i]
            y_stage[i] = y[i] + h * acc
        c = _DOP_C[s]
        if c < 1.0:
            r, r1, r2, r3, F = inputs_at(t + c * h, ref, base_load, lp)
        else:
            r, r1, r2, r3, F = r_end
        u_d, S = closed_loop_rhs_at_inputs(y_stage, r, r1, r2, r3, F, gains, ctrl, pm, p, u_max, f_stage,
                                              layer, valve)
        if c < 1.0:
            stage_margin = _margin(S, u_d, ctrl[2], u_max, layer, valve)
            if stage_margin < margin:
                margin, c_min = stage_margin, c
        for i in range(n):
            k[s, i] = f_stage[i]
    return margin, c_min


@kernel(inline="always")
def _explicit_solution(h, y, k, y_new):
    """DOP853's 8th-order solution from its stages into ``y_new``; False if not finite."""
    for i in range(y.shape[0]):
        acc = 0.0
        for j in range(_DOP_STAGES):
            acc += _DOP_B[j] * k[j, i]
        y_new[i] = y[i] + h * acc
        if not math.isfinite(y_new[i]):
            return False
    return True


@kernel(inline="always")
def _explicit_error(h, y, y_new, k, rtol, atol):
    """DOP853's scaled error norm (its 5th-order estimate corrected by the 3rd-order one, as
    in Hairer's code); k[12] is f at the step's end."""
    n = y.shape[0]
    err5 = err3 = 0.0
    for i in range(n):
        scale = atol[i] + rtol * max(abs(y[i]), abs(y_new[i]))
        a5 = a3 = 0.0
        for j in range(_DOP_STAGES + 1):
            a5 += _DOP_E5[j] * k[j, i]
            a3 += _DOP_E3[j] * k[j, i]
        err5 += (a5 / scale) ** 2
        err3 += (a3 / scale) ** 2
    if err5 == 0.0 and err3 == 0.0:
        return 0.0
    norm = h * err5 / math.sqrt((err5 + 0.01 * err3) * n)
    return norm if math.isfinite(norm) else math.inf


@kernel(inline="always")
def _dense_coefficients(h, y, y_new, k, poly):
    """DOP853's 7th-order dense output over the step, from all 16 stages, into ``poly``."""
    for i in range(y.shape[0]):
        dy = y_new[i] - y[i]
        poly[0, i] = dy
        poly[1, i] = h * k[0, i] - dy
        poly[2, i] = 2.0 * dy - h * (k[_DOP_STAGES, i] + k[0, i])
        for q in range(4):
            acc = 0.0
            for j in range(_DOP_EXTENDED):
                acc += _DOP_D[q, j] * k[j, i]
            poly[3 + q, i] = h * acc


@kernel(inline="always")
def _dense_value(theta, y0, poly, i):
    """State ``i`` at the fraction ``theta`` of the step (:func:`_dense_coefficients`)."""
    value = 0.0
    for q in range(dop.INTERPOLATOR_POWER):
        value = (value + poly[dop.INTERPOLATOR_POWER - 1 - q, i]) * (theta if q % 2 == 0 else 1.0 - theta)
    return y0 + value


@kernel
def integrate(gains, ctrl, pm, p, ref, base_load, lp, u_max, duration, sample_time, r_samples, breakpoints,
              rtol, atol, h_max, max_steps, position_limit, explicit_rtol, samples_out):
    """Integrate the closed loop from rest over [0, duration] and score it.

    Its variant :data:`integrate_auto` (``solver.method: auto``) may take DOP853 steps where
    S is outside the boundary layer: there the reaching law's stiffness is gone (S decays at
    K, at most a few thousand 1/s), and on the lightly damped oscillations an explicit pair of
    order 8 takes far fewer steps than RODAS, each without a Jacobian or an LU. It is tried
    after RODAS steps there and kept while its steps are EXPLICIT_GAIN times as long as
    RODAS's; inside the layer (S decays at Q/phi + K, up to 1e6 1/s) every step is RODAS's.
    Both methods share the held branches and the switching-point handling.

    Parameters
    ----------
    gains, ctrl, pm, p, ref : ndarray
        Packed gains (c1, c2, Q, K), controller settings, the plant model the controller is
        designed on, the true plant's parameters and the reference.
    base_load : float
        Constant part F0 of the load force, N.
    lp : ndarray
        Packed load profile (eha.load.LoadProfile) on top of F0.
    u_max : float
        Valve input limit, V (``inf`` for none).
    duration, sample_time : float
        Run length T and sampling period Ts, s; samples t_k = k Ts for k = 0 .. round(T/Ts) - 1.
    r_samples : ndarray
        The reference at the samples, cm (the same for every gain set of a batch).
    breakpoints : ndarray
        Times where the reference's third derivative or the load jumps, s (sorted); steps end
        exactly there.
    rtol : float
        Relative tolerance of the local error.
    atol : ndarray
        Absolute tolerance per state.
    h_max : float
        Largest step, s.
    max_steps : int
        Step budget (all attempts); exceeding it ends the run as STEP_LIMIT.
    position_limit : float
        |x1| beyond this, cm, counts as divergence.
    explicit_rtol : float
        Relative tolerance of :data:`integrate_auto`'s DOP853 steps; unused here.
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
    # the numbers as values, not arrays (eha.plant.parameter_values): the same operations on
    # the same numbers, the right-hand side in half the time
    p, pm, ctrl = parameter_values(p), parameter_values(pm), setting_values(ctrl)
    gains = (gains[0], gains[1], gains[2], gains[3])
    phi = ctrl[2]
    n_samples = int(round(duration / sample_time))
    store = samples_out.shape[0] >= n_samples
    y = np.zeros(n)
    y_new = np.empty(n)
    f0 = np.empty(n)
    f1 = np.empty(n)
    ft = np.empty(n)
    jac = np.empty((n, n))
    w = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    work = np.empty((8, n))
    k_explicit = np.empty((_DOP_EXTENDED, n))
    poly = np.empty((dop.INTERPOLATOR_POWER, n))
    y_stage, f_stage = np.empty(n), np.empty(n)
    explicit = was_explicit = False
    # method expm: the numerical steps aim at the grid point ``target`` (-1: none) once the
    # state is where the loop is affine, and the exact steps take over there
    affine = False
    target = -1
    hold, hold_until = AFFINE_HOLD, 0.0
    if _EXPM:
        affine = aff.affine_possible(p, pm, ref, lp)
        n_sub = max(1, int(math.ceil(sample_time / aff.AFFINE_STEP - 1e-9)))
        h_grid = sample_time / n_sub
        omega = ref[3]
        # one model per branch of sat(S/phi) (BELOW, INSIDE, ABOVE), built where first needed
        model_work = np.empty((aff.N_AUGMENTED, aff.N_AUGMENTED))
        propagators = np.empty((3, aff.N_AUGMENTED, aff.N_AUGMENTED))
        observations = np.empty((3, aff.N_ROWS, aff.N_AUGMENTED))
        valve_forms = np.empty((3, 4))
        built = np.zeros(3, dtype=np.int64)  # 0: not yet, 1: built, -1: not finite
        Y = np.empty(aff.N_AUGMENTED)
    # method auto: outside the layer, DOP853 is tried after RODAS steps there, and kept while
    # its steps are EXPLICIT_GAIN times the length of the last RODAS step the error control
    # chose; after a failed trial the next one waits twice as many RODAS steps
    prefer_explicit = False
    h_rodas = 0.0
    explicit_steps = 0
    rodas_wait, backoff = 0, TRIAL_BACKOFF

    t = 0.0
    r, r1, r2, r3, F = inputs_at(t, ref, base_load, lp)  # the reference at t, where f0 is taken
    u_demand = S = 0.0
    # f0 (with u_demand and S) is to be evaluated at (t, y): at the start, at a segment's start
    # and on new branches. One evaluation site for all of them (and one Jacobian's) keeps the
    # compiled kernel small: every site inlines the whole closed loop.
    refresh = True
    if store:
        for i in range(n):
            samples_out[0, i] = y[i]
    sse = (y[0] - r_samples[0]) ** 2
    next_sample = 1

    n_steps = 0
    h = min(H_START, h_max)
    have_prev = False
    h_prev = err_prev = 1.0
    norm = 0.0
    pending = False  # the last step ended just before a switching point
    next_layer = next_valve = FREE
    n_bp = breakpoints.shape[0]
    segment = 0
    while segment < n_bp and breakpoints[segment] <= t:
        segment += 1

    while t < duration and next_sample < n_samples:
        t_stop = min(breakpoints[segment] if segment < n_bp else duration, duration)
        at_target = False
        if _EXPM and target >= 0:
            t_target = target * h_grid
            if t_target < t_stop - 1e-12 * max(1.0, t_stop):
                t_stop = t_target
                at_target = True
        # the branches held for this step: the ones the state is on (chosen once f0 is known)
        # or, when the last step ended just before a switching point, the ones past it; f0 is
        # their right-hand side
        if pending:
            layer, valve = next_layer, next_valve
            refresh = True
        else:
            layer = valve = FREE
        choose = not pending
        pending = False
        linearize = True
        secants = 0
        shortened = False
        aimed = False  # this attempt's length aims just before a switching point
        h_wanted = 0.0  # the step the error control accepted before it was aimed
        while True:
            if linearize:
                if refresh:
                    u_demand, S = closed_loop_rhs_at_inputs(y, r, r1, r2, r3, F, gains, ctrl, pm, p, u_max, f0,
                                                               layer, valve)
                    refresh = False
                if choose:
                    layer, valve = branch_of(S, phi), branch_of(u_demand, u_max)
                    choose = False
                margin_start = _margin(S, u_demand, phi, u_max, layer, valve)
                explicit = _AUTO and prefer_explicit and (layer == ABOVE or layer == BELOW)
                exponent = 0.125 if explicit else 0.25  # of the step-size control
                if not explicit:
                    _jacobian(t, y, f0, r, r1, r2, r3, F, gains, ctrl, pm, p, ref, base_load, lp, u_max, layer,
                              valve, jac, ft, f1)
                linearize = False
            last = t + h >= t_stop - 1e-12 * max(1.0, t_stop)
            if last:
                h = t_stop - t
            n_steps += 1
            if n_steps > max_steps:
                return math.inf, STEP_LIMIT, n_steps
            if h < 1e-14 * max(1.0, t):
                return math.inf, STEP_UNDERFLOW, n_steps
            # at a breakpoint, the reference's limit from the left (its third derivative jumps)
            r_end = inputs_at(t_stop * (1.0 - _EPS) if last and not at_target else (t_stop if last else t + h),
                              ref, base_load, lp)
            if _AUTO and explicit:
                for i in range(n):
                    k_explicit[0, i] = f0[i]
                # np.int64: constants would reach the call as literal types, and every pair of
                # them compiles the stages, with the closed loop inlined, once more (2 s)
                stage_margin, stage_c = _explicit_stages(np.int64(1), np.int64(_DOP_STAGES), t, h, y, k_explicit,
                                                         y_stage, f_stage, r_end, gains, ctrl, pm, p, ref,
                                                         base_load, lp, u_max, layer, valve)
                norm = 0.0 if _explicit_solution(h, y, k_explicit, y_new) else math.inf
            else:
                norm, stage_margin, stage_c = _rodas_step(t, h, y, f0, jac, ft, r_end, gains, ctrl, pm, p, ref,
                                                          base_load, lp, u_max, layer, valve, rtol, atol, w, piv,
                                                          work, y_new)
            if not norm <= 1.0:
                h = _retry_length(h, norm, exponent)
                shortened = True
                aimed = False
                continue
            u_end, S_end = closed_loop_rhs_at_inputs(y_new, r_end[0], r_end[1], r_end[2], r_end[3], r_end[4],
                                                        gains, ctrl, pm, p, u_max, f1, layer, valve)
            if _AUTO and explicit:
                # the error estimate needs f at the step's end (stage 13)
                for i in range(n):
                    k_explicit[_DOP_STAGES, i] = f1[i]
                norm = _explicit_error(h, y, y_new, k_explicit, explicit_rtol, atol)
                if not norm <= 1.0:
                    h = _retry_length(h, norm, exponent)
                    shortened = True
                    aimed = False
                    continue
            margin_end = _margin(S_end, u_end, phi, u_max, layer, valve)
            if margin_end > 0.0 and stage_margin > 0.0:
                break  # stays on its branches (always, on the free ones): accepted
            secants += 1
            shortened = True
            aimed = False
            # secant estimate of the first switching point, from the end or an inner stage
            c_hit, margin_hit = (1.0, margin_end) if margin_end <= 0.0 else (stage_c, stage_margin)
            theta = c_hit * margin_start / (margin_start - margin_hit) if margin_start > 0.0 else -1.0
            if secants > MAX_SECANTS or theta < 0.0:
                # give up holding the branches: step over the kinks under error control
                layer = valve = FREE
            elif theta >= SWITCH_AT_START:
                if not aimed:
                    h_wanted = h
                h *= SECANT_TARGET * theta  # same start and branches: same Jacobian
                aimed = True
                # the branches past the switching point, for the step after this one
                next_layer = branch_of(S_end, phi) if limiter_margin(S_end, phi, layer) <= 0.0 else layer
                next_valve = branch_of(u_end, u_max) if limiter_margin(u_end, u_max, valve) <= 0.0 else valve
                continue
            else:
                # the switching point is at the start of the step: hold the branches past it
                if limiter_margin(S_end, phi, layer) <= 0.0:
                    layer = branch_of(S_end, phi)
                if limiter_margin(u_end, u_max, valve) <= 0.0:
                    valve = branch_of(u_end, u_max)
            # the same start on the new branches: f0 and the Jacobian again
            refresh = linearize = True

        if abs(y_new[0]) > position_limit:
            return math.inf, DIVERGED, n_steps
        if aimed and layer != FREE:
            # ended just before a switching point: the next step holds the branches past it.
            # A DOP853 step is long enough for the secant to stop well short of the point; such
            # a step counts as an ordinary one, and the next aims again from closer.
            pending = True
            if explicit:
                left = math.inf
                if next_layer != layer:
                    left = limiter_margin(S_end, phi, layer) / phi
                if next_valve != valve:
                    left = min(left, limiter_margin(u_end, u_max, valve) / u_max)
                if left > AIM_TOLERANCE:
                    pending = False
                    aimed = False
        # f1 is the derivative at the new point on the branches it is on: the held ones (its
        # margins are positive) or the free ones
        u_demand, S = u_end, S_end

        t_new = t_stop if last else t + h
        # Samples in (t, t_new]: cubic Hermite between (y, f0) and (y_new, f1) after a RODAS
        # step, DOP853's dense output after an explicit one.
        h_step = t_new - t
        if _AUTO and explicit and next_sample < n_samples and next_sample * sample_time <= t_new + 1e-12 * max(1.0, t_new):
            _explicit_stages(np.int64(_DOP_STAGES + 1), np.int64(_DOP_EXTENDED), t, h, y, k_explicit, y_stage,
                             f_stage, r_end, gains, ctrl, pm, p, ref, base_load, lp, u_max, layer, valve)
            _dense_coefficients(h, y, y_new, k_explicit, poly)
        while next_sample < n_samples:
            ts = next_sample * sample_time
            if ts > t_new + 1e-12 * max(1.0, t_new):
                break
            theta_s = min(1.0, (ts - t) / h_step)
            if _AUTO and explicit:
                x1 = _dense_value(theta_s, y[0], poly, 0)
            else:
                x1 = _hermite(theta_s, h_step, y[0], y_new[0], f0[0], f1[0])
            if store:
                samples_out[next_sample, 0] = x1
                for i in range(1, n):
                    samples_out[next_sample, i] = (_dense_value(theta_s, y[i], poly, i) if _AUTO and explicit else
                                                   _hermite(theta_s, h_step, y[i], y_new[i], f0[i], f1[i]))
            e = x1 - r_samples[next_sample]
            sse += e * e
            next_sample += 1

        if _AUTO:
            chosen = not (shortened or aimed or last)  # a step whose length the error control chose
            if explicit:
                explicit_steps += chosen
                if chosen and explicit_steps >= TRIAL_STEPS:
                    if h_step < EXPLICIT_GAIN * h_rodas:
                        prefer_explicit = False
                        rodas_wait, backoff = backoff, min(2 * backoff, TRIAL_BACKOFF_MAX)
                    elif explicit_steps >= EXPLICIT_RUN:
                        # a won trial: back to RODAS for a few steps, so that the comparison
                        # follows what RODAS would take now
                        prefer_explicit = False
                        rodas_wait, backoff = TRIAL_STEPS, TRIAL_BACKOFF
            else:
                if chosen:
                    h_rodas = h_step
                if layer == ABOVE or layer == BELOW:
                    rodas_wait -= 1
                    if rodas_wait <= 0 and h_rodas > 0.0:
                        prefer_explicit = True
                        explicit_steps = 0

        # next step size: Gustafsson's predictive controller from the last accepted step (for
        # RODAS steps; the explicit steps' standard one), no growth right after a rejection or
        # a shortening
        if explicit != was_explicit:
            have_prev = False
        was_explicit = explicit
        fac = step_divisor(norm ** exponent / SAFETY)
        if have_prev and not explicit:
            fac_pred = (h_prev / h_step) * (norm * norm / err_prev) ** 0.25 / SAFETY
            fac = max(fac, step_divisor(fac_pred))
        have_prev = True
        h_prev = h_step
        err_prev = max(1e-2, norm)
        h_next = h_step / fac
        if shortened:
            h_next = min(h_next, h_step)
        if aimed:
            # past a switching point, carry on with the step the error control wanted, not
            # with the cut one (which may be tiny) nor with its error's prediction
            h_next = max(h_next, h_wanted)
            have_prev = False
        for i in range(n):
            y[i] = y_new[i]
            f0[i] = f1[i]
        t = t_new
        r, r1, r2, r3, F = r_end
        h = min(h_next, h_max)
        if last and not at_target:
            segment += 1
            # the next segment starts from the derivative with the new edge's jerk, and small
            r, r1, r2, r3, F = inputs_at(t, ref, base_load, lp)
            refresh = True
            h = min(h, H_RESTART)
            have_prev = False

        if _EXPM and affine:
            if target >= 0 and t >= target * h_grid - 1e-12 * max(1.0, t):
                # on the grid point the steps aimed at (or on a breakpoint there)
                target = -1
                branch = branch_of(S, phi)
                model = branch + 1  # BELOW, INSIDE, ABOVE: 0, 1, 2
                entering = not pending and aff.in_affine_regime(S, u_demand, y[2], phi, u_max, pm, ctrl[3])
                if entering and built[model] == 0:
                    ok = aff.affine_model(y, r, r1, r2, r3, F, omega, gains, ctrl, pm, p, u_max, branch, h_grid,
                                          model_work, observations[model], valve_forms[model], propagators[model])
                    built[model] = 1 if ok else -1
                if entering and built[model] == 1:
                    aff.augmented_state(y, r, r1, r2, r3, F, omega, Y)
                    grid, next_sample, sse, segment, exact_steps, outcome = aff.affine_phase(
                        Y, propagators[model], observations[model], valve_forms[model], int(round(t / h_grid)), n_sub,
                        h_grid, next_sample, n_samples, r_samples, samples_out, sse, breakpoints, segment, ref,
                        base_load, lp, omega, phi, u_max, branch, pm, ctrl[3], position_limit)
                    n_steps += exact_steps
                    if outcome == aff.DIVERGED:
                        return math.inf, DIVERGED, n_steps
                    if outcome == aff.FINISHED:
                        break
                    if exact_steps > 0:
                        # the numerical steps go on from where the exact ones stopped
                        t = grid * h_grid
                        for i in range(n):
                            y[i] = Y[i]
                        r, r1, r2, r3, F = inputs_at(t, ref, base_load, lp)
                        refresh = True
                        have_prev = False
                        h = min(h, h_grid)
                    hold = AFFINE_HOLD if exact_steps >= AFFINE_SHORT else min(2 * hold, AFFINE_HOLD_MAX)
                else:
                    hold = min(2 * hold, AFFINE_HOLD_MAX)
                hold_until = t + hold * h_grid
            elif (target < 0 and not pending and t >= hold_until
                  and aff.in_affine_regime(S, u_demand, y[2], phi, u_max, pm, ctrl[3])):
                target = int(math.floor(t / h_grid + 1e-9)) + 1

    if not math.isfinite(sse):
        return math.inf, DIVERGED, n_steps
    return sse, OK, n_steps


#: :func:`integrate` with DOP853 where the loop is not stiff (``solver.method: auto``), the
#: same code compiled with ``_AUTO`` true; needs ``explicit_rtol`` > 0.
integrate_auto = kernel_variant(integrate, "integrate_auto", _AUTO=True)
#: :data:`integrate_auto` with exact steps (:mod:`eha.affine`) wherever the loop is affine
#: (``solver.method: expm``).
integrate_expm = kernel_variant(integrate, "integrate_expm", _AUTO=True, _EXPM=True)
