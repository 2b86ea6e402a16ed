"""Simulate and score the closed loop: one gain set with its trajectory, or a batch of SSEs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ._jit import kernel, kernel_variant
from .closed_loop import N_STATES, inputs_at
from .controllers import SlidingModeController, control_law, make_controller
from .ensemble import Ensemble
from .integrator import OK, STATUS_NAMES, integrate, integrate_auto, integrate_expm
from .reference import reference_series
from .sampled import integrate_sampled
from .scenario import Scenario, SolverSettings

_NO_SAMPLES = np.empty((0, N_STATES))


@dataclass(frozen=True)
class Trajectory:
    """A closed-loop run sampled at t_k = k Ts, arrays by name (python-control style).

    Attributes
    ----------
    t : ndarray
        Sample times, s.
    r, x1, e : ndarray
        Reference, position and tracking error e = x1 - r, cm.
    x2 : ndarray
        Velocity, cm/s.
    x3 : ndarray
        Load pressure, N/cm^2.
    z : ndarray
        Integral of the tracking error, cm s (the controller's z_k under sampled-data control).
    u : ndarray
        Applied (saturated) valve input, V; under sampled-data control the value held since
        the last controller sample (so constant between samples).
    u_demand : ndarray
        Control law output before saturation, V (held, likewise).
    S : ndarray
        Sliding variable of the controller (as the law last computed it, likewise).
    status : str
        "ok", or why the run stopped ("diverged", "step limit", "step underflow"); after a
        stop the arrays hold NaN.
    n_steps : int
        Integrator steps attempted.
    """

    t: np.ndarray
    r: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    x3: np.ndarray
    z: np.ndarray
    u: np.ndarray
    u_demand: np.ndarray
    S: np.ndarray
    e: np.ndarray
    status: str
    n_steps: int
    sse: float

    COLUMNS = ("t", "r", "x1", "x2", "x3", "z", "u", "u_demand", "S", "e")

    def to_pandas(self) -> pd.DataFrame:
        """The sampled signals as a DataFrame, one column per signal."""
        return pd.DataFrame({name: getattr(self, name) for name in self.COLUMNS})


def check_gains(gains: np.ndarray | list, controller: SlidingModeController) -> np.ndarray:
    """Gains as a float (n, 4) array; ValueError naming the problem otherwise."""
    arr = np.asarray(gains, dtype=np.float64)
    names = list(controller.gain_names)
    if arr.ndim not in (1, 2) or arr.shape[-1] != len(names):
        raise ValueError(
            f"gains must have shape (4,) or (n, 4) for {names}, got shape {arr.shape}"
        )
    arr2 = np.atleast_2d(arr)
    bad = ~np.isfinite(arr2)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"gains must be finite numbers; gain {names[col]} is {arr2[row, col]}")
    return arr2


def check_timing(scenario: Scenario, controller: SlidingModeController) -> None:
    """ValueError if the controller's sample time does not fit the run."""
    tc = controller.sample_time
    if tc is not None and tc > scenario.duration:
        raise ValueError(
            f"controller.sample_time must be <= duration ({scenario.duration} s), got {tc!r}"
        )


def _kernel_args(scenario: Scenario, controller: SlidingModeController,
                 plants: np.ndarray | None = None, loads: np.ndarray | None = None) -> tuple:
    """Arguments of the batch kernels after the gains; ``plants`` (m, 9) and ``loads`` (m,)
    are the true plants and constant loads of an ensemble (default: the scenario's one)."""
    check_timing(scenario, controller)
    solver = scenario.solver
    if plants is None:
        plants = scenario.plant.packed()[None, :]
        loads = np.array([float(scenario.disturbance)])
    return (
        controller.packed(),
        scenario.controller_model.packed(),
        np.ascontiguousarray(plants, dtype=np.float64),
        np.ascontiguousarray(loads, dtype=np.float64),
        scenario.reference.packed(),
        scenario.load.packed(),
        scenario.plant.saturation,
        float(scenario.duration),
        float(scenario.sample_time),
        reference_series(scenario.sample_times(), scenario.reference.packed())[:, 0].copy(),
        scenario.breakpoints(),
        float(solver.sampled_rtol if controller.sample_time is not None else solver.rtol),
        np.asarray(solver.atol, dtype=np.float64),
        float(solver.h_max),
        int(solver.max_steps),
        float(solver.position_limit),
        float(solver.explicit_rtol if solver.method != "rodas" else 0.0),
    )


# The batch loop is compiled once per kind of loop, continuous and sampled-data, so that a
# process using one of them (the paper's runs: continuous) compiles only that integrator
# (numba does not cache a kernel that takes the integrator as an argument).
@kernel
def _sse_batch_continuous(gains, ctrl, pm, plants, loads, ref, lp, u_max, duration, sample_time, r_samples,
                          breakpoints, rtol, atol, h_max, max_steps, position_limit, explicit_rtol):
    """SSE, status and steps of every gain set (rows of ``gains``) on every plant (rows of
    ``plants``, with its constant load), as (n_gains, n_plants) arrays."""
    n, m = gains.shape[0], plants.shape[0]
    out = np.empty((n, m))
    status = np.empty((n, m), dtype=np.int64)
    steps = np.empty((n, m), dtype=np.int64)
    no_samples = np.empty((0, 4))
    for i in range(n):
        for j in range(m):
            out[i, j], status[i, j], steps[i, j] = integrate(
                gains[i], ctrl, pm, plants[j], ref, loads[j], lp, u_max, duration, sample_time, r_samples,
                breakpoints, rtol, atol, h_max, max_steps, position_limit, explicit_rtol, no_samples)
    return out, status, steps


@kernel
def _sse_batch_sampled(gains, ctrl, pm, plants, loads, ref, lp, u_max, duration, sample_time, r_samples,
                       breakpoints, rtol, atol, h_max, max_steps, position_limit, explicit_rtol):
    """:func:`_sse_batch_continuous` for a sampled-data controller (``ctrl[5]`` = Tc > 0);
    ``explicit_rtol`` is unused (the integrator between samples is explicit throughout)."""
    n, m = gains.shape[0], plants.shape[0]
    out = np.empty((n, m))
    status = np.empty((n, m), dtype=np.int64)
    steps = np.empty((n, m), dtype=np.int64)
    no_samples = np.empty((0, 4))
    no_controls = np.empty((0, 3))
    for i in range(n):
        for j in range(m):
            out[i, j], status[i, j], steps[i, j] = integrate_sampled(
                gains[i], ctrl, pm, plants[j], ref, loads[j], lp, u_max, duration, sample_time, r_samples,
                breakpoints, rtol, atol, h_max, max_steps, position_limit, no_samples, no_controls)
    return out, status, steps


#: :func:`_sse_batch_continuous` on :func:`eha.integrator.integrate_auto` (``solver.method: auto``).
_sse_batch_auto = kernel_variant(_sse_batch_continuous, "_sse_batch_auto", integrate=integrate_auto)
#: ... and on :func:`eha.integrator.integrate_expm` (``solver.method: expm``).
_sse_batch_expm = kernel_variant(_sse_batch_continuous, "_sse_batch_expm", integrate=integrate_expm)
_BATCHES = {"rodas": _sse_batch_continuous, "auto": _sse_batch_auto, "expm": _sse_batch_expm}
_INTEGRATORS = {"rodas": integrate, "auto": integrate_auto, "expm": integrate_expm}


def _sse_batch(method: str, gains: np.ndarray, ctrl: np.ndarray, *args) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if ctrl[5] > 0.0:
        return _sse_batch_sampled(gains, ctrl, *args)
    return _BATCHES[method](gains, ctrl, *args)


@kernel
def _controls_at_samples(samples, t, ref, base_load, lp, gains, ctrl, pm, u_max):
    """The continuous law's u, u_d and S at the sampled states."""
    n = samples.shape[0]
    u = np.empty(n)
    u_demand = np.empty(n)
    S = np.empty(n)
    for i in range(n):
        r, r1, r2, r3, load = inputs_at(t[i], ref, base_load, lp)
        ud, s = control_law(samples[i, 0], samples[i, 1], samples[i, 2], samples[i, 3],
                            r, r1, r2, r3, gains, ctrl, load, pm)
        u_demand[i] = ud
        u[i] = min(u_max, max(-u_max, ud))
        S[i] = s
    return u, u_demand, S


@dataclass(frozen=True)
class BatchResult:
    """SSE of each gain set of a batch, with the integrator's status and step count: (n,)
    arrays for one plant, (n, n_plants) for an ensemble."""

    sse: np.ndarray
    status: np.ndarray
    n_steps: np.ndarray

    @property
    def diverged(self) -> np.ndarray:
        """True where the run did not finish (its SSE is ``inf``)."""
        return self.status != OK


def sse_batch(scenario: Scenario, controller: str | SlidingModeController, gains) -> BatchResult:
    """Score an (n, 4) batch of gain sets in one compiled call; never raises on divergence."""
    ctrl = make_controller(controller)
    g = check_gains(gains, ctrl)
    sse_values, status, steps = _sse_batch(scenario.solver.method, np.ascontiguousarray(g),
                                           *_kernel_args(scenario, ctrl))
    return BatchResult(sse_values[:, 0], status[:, 0], steps[:, 0])


def sse_ensemble(scenario: Scenario, controller: str | SlidingModeController, gains,
                 ensemble: Ensemble) -> BatchResult:
    """Score an (n, 4) batch of gain sets on every plant of an ensemble in one compiled call.

    The controller is designed on ``scenario.controller_model`` (the nominal plant); each
    member is a true plant with its constant load (N), under the scenario's load profile.

    Returns
    -------
    BatchResult
        (n, n_plants) arrays; ``inf`` SSE where a run diverged.
    """
    ctrl = make_controller(controller)
    g = check_gains(gains, ctrl)
    sse_values, status, steps = _sse_batch(scenario.solver.method, np.ascontiguousarray(g),
                                           *_kernel_args(scenario, ctrl, ensemble.packed(), ensemble.loads))
    return BatchResult(sse_values, status, steps)


def sse(scenario: Scenario, controller: str | SlidingModeController, gains) -> float | np.ndarray:
    """Sum of squared tracking errors, eq. (24), in cm^2.

    Parameters
    ----------
    scenario : Scenario
    controller : "msmc", "csmc" or a controller object
    gains : array_like, shape (4,) or (n, 4)
        (c1, c2, Q, K) per gain set.

    Returns
    -------
    float or ndarray
        The SSE (``inf`` for a run that diverged), a float for one gain set, (n,) for a batch.
    """
    single = np.ndim(gains) == 1
    result = sse_batch(scenario, controller, gains).sse
    return float(result[0]) if single else result


def simulate(scenario: Scenario, controller: str | SlidingModeController, gains) -> Trajectory:
    """Simulate one gain set and return its sampled trajectory.

    Parameters
    ----------
    scenario : Scenario
    controller : "msmc", "csmc" or a controller object
    gains : array_like, shape (4,)
        (c1, c2, Q, K).
    """
    ctrl = make_controller(controller)
    g = check_gains(gains, ctrl)
    if g.shape[0] != 1 or np.ndim(gains) != 1:
        raise ValueError(f"simulate takes one gain set of shape (4,), got shape {np.shape(gains)}")
    (c, pm, plants, loads, ref, lp, u_max, *rest, explicit_rtol) = _kernel_args(scenario, ctrl)
    samples = np.full((scenario.n_samples, N_STATES), np.nan)
    controls = np.full((scenario.n_samples, 3), np.nan)
    if ctrl.sample_time is None:
        run = _INTEGRATORS[scenario.solver.method]
        value, status, steps = run(g[0], c, pm, plants[0], ref, loads[0], lp, u_max, *rest, explicit_rtol, samples)
    else:
        value, status, steps = integrate_sampled(g[0], c, pm, plants[0], ref, loads[0], lp, u_max, *rest,
                                                 samples, controls)
    t = scenario.sample_times()
    ref_values = reference_series(t, ref)
    if ctrl.sample_time is None:
        u, u_demand, S = _controls_at_samples(samples, t, ref, loads[0], lp, g[0], c, pm, u_max)
    else:  # the values the controller held at each sample
        u, u_demand, S = controls[:, 0].copy(), controls[:, 1].copy(), controls[:, 2].copy()
    return Trajectory(
        t=t, r=ref_values[:, 0], x1=samples[:, 0], x2=samples[:, 1], x3=samples[:, 2],
        z=samples[:, 3], u=u, u_demand=u_demand, S=S, e=samples[:, 0] - ref_values[:, 0],
        status=STATUS_NAMES[int(status)], n_steps=int(steps), sse=float(value),
    )


def compile_kernels(sampled: bool = False, method: str = SolverSettings.method) -> None:
    """Compile the kernels of a tuning job, or load them from numba's cache.

    A batch of SSEs (the optimiser's and the validation's) and one trajectory, for
    continuous control with ``method`` (``solver.method``) or, with ``sampled``, for a
    sampled-data controller. A sweep calls this once before its workers run them, so that
    they load the cache instead of each compiling the same kernels at the same time.
    """
    ctrl = make_controller("msmc")
    if sampled:
        ctrl = type(ctrl)(sample_time=1e-3)
    scenario = Scenario(duration=2e-3, solver=SolverSettings(method=method))
    gains = ctrl.bounds_array().mean(axis=1)
    sse_batch(scenario, ctrl, gains[None, :])
    simulate(scenario, ctrl, gains)
