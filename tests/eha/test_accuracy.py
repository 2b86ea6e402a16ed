"""Accuracy of the compiled integrator against a converged LSODA solution, batch/single
consistency and divergence handling."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import eha
from eha.integrator import OK
from reference_solution import lsoda_sse

TOLERANCE = 1e-3  # relative SSE error allowed against the reference (0.1 %)
# Floor of the comparison, cm^2 (an RMS error of 1e-5 cm over the 8000 samples): without load
# the CSMC at the all-high or all-zero corner tracks to rounding level (SSE 1e-17 to 1e-7 cm^2
# depending on the solver's atol), where a relative error is meaningless.
SSE_FLOOR = 1e-6
# ... except at the all-zero corner without load: no feedback at all (c = Q = K = 0), so S' = 0
# and the tracking error is the double integral of whatever S the solver's local errors leave
# (1e-6 to 1e-5 cm/s, within atol), 3e-4 cm at 8 s. Its SSE, 1e-7 to 1e-4 cm^2, does not
# converge with rtol for either version (0.2.0: 3.8e-7, 2.3e-5, 2.5e-7, 1.2e-5 at rtol 1e-5 to
# 1e-8; 0.3.0: 9.6e-5, 1.7e-5, 9.6e-5, 1.1e-6), against 4.2e-7 converged; an RMS error of
# 1e-4 cm, a ten-thousandth of the step, is what it is checked for.
UNCONTROLLED_SSE_FLOOR = 1e-3
CONTROLLERS = ("msmc", "csmc")
METHODS = eha.scenario.METHODS  # RODAS throughout, and DOP853 where the loop is not stiff


def _scenario(method: str, **changes) -> eha.Scenario:
    return eha.Scenario(solver=eha.SolverSettings(method=method), **changes)


def _poorly_damped(controller: str, disturbance: float, gains) -> bool:
    """MSMC gain sets with c1 < 50 (5 % of its range) under a load of 5000 N or more: with
    almost no proportional term on the tracking error, the actuator rings for seconds with the
    valve saturated before it is caught on the sliding surface (SSE 20 to 10000 times the
    optimum). The SSE itself is ill-conditioned there (test_poorly_damped_sse_is_ill_conditioned),
    so the default tolerances are off by up to 10 % (0.3 % typically), and tight ones converge
    (test_poorly_damped_gains_converge_with_the_tolerance)."""
    return controller == "msmc" and disturbance >= 5000.0 and gains[0] < 50.0


def _corners(controller: str) -> list[np.ndarray]:
    """All-high, all-low (zeros) and two mixed corners of the default bounds."""
    b = eha.make_controller(controller).bounds_array()
    lo, hi = b[:, 0], b[:, 1]
    return [hi.copy(), lo.copy(), np.where([1, 0, 1, 0], hi, lo), np.where([0, 1, 0, 1], hi, lo)]


def _random_sets(controller: str, n: int, seed: int) -> np.ndarray:
    b = eha.make_controller(controller).bounds_array()
    rng = np.random.default_rng(seed)
    return b[:, 0] + rng.random((n, 4)) * (b[:, 1] - b[:, 0])


def _check_against_reference(scenario, controller, gains):
    ours = eha.sse_batch(scenario, controller, gains)
    assert np.all(ours.status == OK), ours.status
    for g, value in zip(gains, ours.sse):
        reference, _ = lsoda_sse(scenario, controller, g)
        floor = UNCONTROLLED_SSE_FLOOR if not np.any(g) else SSE_FLOOR
        assert value == pytest.approx(reference, rel=TOLERANCE, abs=floor), (controller, g, value, reference)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("disturbance", [0.0, 5000.0, 10500.0])
def test_sse_matches_reference(controller, disturbance, method):
    gains = np.vstack(_corners(controller) + [_random_sets(controller, 2, seed=7)])
    gains = np.array([g for g in gains if not _poorly_damped(controller, disturbance, g)])
    _check_against_reference(_scenario(method, disturbance=disturbance), controller, gains)


@pytest.mark.slow
@pytest.mark.parametrize("gains, disturbance", [
    ((0.0, 1e4, 1e5, 0.0), 7500.0),
    ((0.0, 1e4, 0.0, 1e3), 10500.0),
    ((24.586107, 8391.24848, 46630.3197, 127.202916), 10500.0),
])
def test_poorly_damped_gains_converge_with_the_tolerance(gains, disturbance):
    scenario = eha.Scenario(disturbance=disturbance)
    reference, _ = lsoda_sse(scenario, "msmc", gains)
    assert eha.sse(scenario, "msmc", gains) == pytest.approx(reference, rel=0.15)
    tight = eha.Scenario(disturbance=disturbance, solver=eha.SolverSettings(
        rtol=1e-8, atol=(1e-10, 1e-9, 1e-6, 1e-12), max_steps=2_000_000))
    assert eha.sse(tight, "msmc", gains) == pytest.approx(reference, rel=TOLERANCE)


def test_poorly_damped_sse_is_ill_conditioned():
    # The SSE's condition number with respect to the load, from the 10500 N load moved by
    # +-1e-7 of itself (1 mN), all runs converged (rtol 1e-9): about 1e4 at a poorly damped
    # corner (so a 0.1 % match there needs a global accuracy near 1e-7, which no solver reaches
    # at rtol 1e-5), about 2 at ordinary gains.
    tight = eha.SolverSettings(rtol=1e-9, atol=(1e-11, 1e-10, 1e-7, 1e-13), max_steps=2_000_000)

    def condition(gains, rel=1e-7):
        base = eha.sse(eha.Scenario(disturbance=10500.0, solver=tight), "msmc", gains)
        moved = [eha.sse(eha.Scenario(disturbance=10500.0 * (1 + d), solver=tight), "msmc", gains)
                 for d in (rel, -rel)]
        return min(abs(m / base - 1.0) for m in moved) / rel

    assert condition((0.0, 1e4, 1e5, 0.0)) > 1e3
    assert condition((500.0, 5000.0, 5e4, 500.0)) < 10.0


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("disturbance", [0.0, 5000.0, 10500.0])
def test_sse_matches_reference_sweep(controller, disturbance, method):
    b = eha.make_controller(controller).bounds_array()
    corners = np.array(list(itertools.product(*[(lo, hi) for lo, hi in b])))
    gains = np.vstack([corners, _random_sets(controller, 30, seed=11)])
    gains = np.array([g for g in gains if not _poorly_damped(controller, disturbance, g)])
    _check_against_reference(_scenario(method, disturbance=disturbance), controller, gains)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_batch_equals_single(controller, method):
    scenario = _scenario(method)
    gains = np.vstack([_random_sets(controller, 5, seed=3), _corners(controller)])
    batch = eha.sse_batch(scenario, controller, gains).sse
    single = np.array([eha.sse(scenario, controller, g) for g in gains])
    np.testing.assert_array_equal(batch, single)
    for g, value in zip(gains[:2], batch[:2]):
        assert eha.simulate(scenario, controller, g).sse == value


def test_divergence_is_inf_and_isolated():
    # a poorly tuned CSMC that oscillates with the valve saturating for ~4 s needs ~25 000
    # steps; next to it, two ordinary gain sets that need a few thousand
    gains = np.array([[4051.1, 732.0, 614373.2, 28.4], [1e3, 100.0, 1e4, 100.0], [1e4, 500.0, 1e5, 500.0]])
    full = eha.sse_batch(eha.Scenario(), "csmc", gains)
    assert np.all(full.status == OK) and full.n_steps[0] > 15_000 > full.n_steps[1:].max()

    # a step budget too small for the first member only: it alone is inf and flagged
    budget = eha.Scenario(solver=eha.SolverSettings(max_steps=12_000))
    limited = eha.sse_batch(budget, "csmc", gains)
    assert limited.diverged.tolist() == [True, False, False]
    assert np.isinf(limited.sse[0])
    np.testing.assert_array_equal(limited.sse[1:], full.sse[1:])
    assert eha.simulate(budget, "csmc", gains[0]).status == "step limit"

    # a budget too small for anyone: every member stops, none raises
    starved = eha.sse_batch(eha.Scenario(solver=eha.SolverSettings(max_steps=10)), "csmc", gains)
    assert np.all(np.isinf(starved.sse)) and np.all(starved.diverged)
