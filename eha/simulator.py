"""Simulate and score the closed loop: one gain set with its trajectory, or a batch of SSEs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ._jit import kernel
from .closed_loop import N_STATES
from .controllers import SlidingModeController, control_law, make_controller
from .integrator import OK, STATUS_NAMES, integrate
from .reference import reference_series
from .scenario import Scenario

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
        Integral of the tracking error, cm s.
    u : ndarray
        Applied (saturated) valve input, V.
    u_demand : ndarray
        Control law output before saturation, V.
    S : ndarray
        Sliding variable of the controller.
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


def _kernel_args(scenario: Scenario, controller: SlidingModeController) -> tuple:
    solver = scenario.solver
    return (
        controller.packed(),
        scenario.plant.packed(),
        scenario.reference.packed(),
        float(scenario.disturbance),
        scenario.plant.saturation,
        float(scenario.duration),
        float(scenario.sample_time),
        reference_series(scenario.sample_times(), scenario.reference.packed())[:, 0].copy(),
        np.asarray(scenario.reference.breakpoints(scenario.duration)[1:], dtype=np.float64),
        float(solver.rtol),
        np.asarray(solver.atol, dtype=np.float64),
        float(solver.h_max),
        int(solver.max_steps),
        float(solver.position_limit),
    )


@kernel
def _sse_batch(gains, ctrl, p, ref, load, u_max, duration, sample_time, r_samples, breakpoints,
               rtol, atol, h_max, max_steps, position_limit):
    n = gains.shape[0]
    out = np.empty(n)
    status = np.empty(n, dtype=np.int64)
    steps = np.empty(n, dtype=np.int64)
    no_samples = np.empty((0, 4))
    for i in range(n):
        out[i], status[i], steps[i] = integrate(
            gains[i], ctrl, p, ref, load, u_max, duration, sample_time, r_samples, breakpoints,
            rtol, atol, h_max, max_steps, position_limit, no_samples)
    return out, status, steps


@kernel
def _controls_at_samples(samples, ref_values, gains, ctrl, p, load, u_max):
    n = samples.shape[0]
    u = np.empty(n)
    u_demand = np.empty(n)
    S = np.empty(n)
    for i in range(n):
        r, r1, r2, r3 = ref_values[i, 0], ref_values[i, 1], ref_values[i, 2], ref_values[i, 3]
        ud, s = control_law(samples[i, 0], samples[i, 1], samples[i, 2], samples[i, 3],
                            r, r1, r2, r3, gains, ctrl, load, p)
        u_demand[i] = ud
        u[i] = min(u_max, max(-u_max, ud))
        S[i] = s
    return u, u_demand, S


@dataclass(frozen=True)
class BatchResult:
    """SSE of each gain set of a batch, with the integrator's status and step count."""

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
    sse_values, status, steps = _sse_batch(np.ascontiguousarray(g), *_kernel_args(scenario, ctrl))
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
    args = _kernel_args(scenario, ctrl)
    samples = np.full((scenario.n_samples, N_STATES), np.nan)
    value, status, steps = integrate(g[0], *args, samples)
    t = scenario.sample_times()
    ref_values = reference_series(t, args[2])
    u, u_demand, S = _controls_at_samples(samples, ref_values, g[0], args[0], args[1], args[3], args[4])
    return Trajectory(
        t=t, r=ref_values[:, 0], x1=samples[:, 0], x2=samples[:, 1], x3=samples[:, 2],
        z=samples[:, 3], u=u, u_demand=u_demand, S=S, e=samples[:, 0] - ref_values[:, 0],
        status=STATUS_NAMES[int(status)], n_steps=int(steps), sse=float(value),
    )
