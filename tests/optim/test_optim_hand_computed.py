"""Schedules and single updates checked against values computed by hand.

The two-agent, one-dimension runs reproduce the optimiser's random draws by
replaying a Generator with the same seed in the documented draw order.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha.optim import minimize
from eha.optim._common import gsa_masses, kbest_count, matlab_round
from eha.optim.gsa import gravitational_constant as gsa_G
from eha.optim.pso import inertia_weight
from eha.optim.psogsa import gravitational_constant as psogsa_G
from eha.optim.psogsa import reference_masses

EPS = 2.220446049250313e-16
LOW, HIGH = -10.0, 10.0


def square(X: np.ndarray) -> np.ndarray:
    return (X[:, 0] - 1.0) ** 2


def init_positions(rng: np.random.Generator) -> np.ndarray:
    return LOW + rng.random((2, 1)) * (HIGH - LOW)


# ------------------------------------------------------------------ schedules


def test_pso_inertia_schedule():
    # T = 4: w = 0.9 - 0.5 t/4
    assert [inertia_weight(t, 4, 0.9, 0.4) for t in (1, 2, 3, 4)] == pytest.approx([0.775, 0.65, 0.525, 0.4])
    assert inertia_weight(0, 1000, 0.9, 0.4) == 0.9


def test_gsa_gravity_schedule():
    # G0 = 100, alpha = 20, T = 4: G(t) = 100 exp(-5 t)
    expected = [100 * math.exp(-5.0), 100 * math.exp(-10.0), 100 * math.exp(-15.0), 100 * math.exp(-20.0)]
    assert [gsa_G(t, 4, 100.0, 20.0) for t in (1, 2, 3, 4)] == pytest.approx(expected, rel=1e-15)


def test_psogsa_gravity_schedules():
    assert psogsa_G(1, 2, 1.0, 20.0) == pytest.approx(math.exp(-10.0), rel=1e-15)
    # the authors' code: exp(-23 (t - 1) / T)
    assert psogsa_G(1, 2, 1.0, 23.0, "reference_code") == 1.0
    assert psogsa_G(2, 2, 1.0, 23.0, "reference_code") == pytest.approx(math.exp(-11.5), rel=1e-15)


def test_kbest_schedule_two_agents():
    # N = 2, 2 %: round(2 (0.02 + (1 - t/4) 0.98)) = round(3.02, 1.51 ... ) per t
    # t=1: 2*0.755 = 1.51 -> 2; t=2: 2*0.51 = 1.02 -> 1; t=3: 0.53 -> 1; t=4: 0.04 -> 0, kept at 1
    assert [kbest_count(t, 4, 2, 0.02) for t in (0, 1, 2, 3, 4)] == [2, 2, 1, 1, 1]


def test_kbest_schedule_matches_code_rounding_and_keeps_one():
    assert kbest_count(0, 1000, 50, 0.02) == 50
    assert kbest_count(1000, 1000, 50, 0.02) == 1
    assert kbest_count(500, 1000, 50, 0.02) == 26  # 50 * 0.51 = 25.5 -> 26 (MATLAB round)
    assert kbest_count(1000, 1000, 25, 0.02) == 1  # 0.5 -> 1 (numpy would give 0)
    assert kbest_count(1000, 1000, 10, 0.02) == 1  # code: round(0.2) = 0
    ks = [kbest_count(t, 100, 30, 0.02) for t in range(101)]
    assert all(a >= b for a, b in zip(ks, ks[1:]))


def test_matlab_round():
    assert [matlab_round(v) for v in (0.5, 1.5, 2.5, -0.5, 0.49, 2.0)] == [1, 2, 3, -1, 0, 2]


# --------------------------------------------------------------------- masses


def test_gsa_masses():
    np.testing.assert_allclose(gsa_masses(np.array([1.0, 2.0, 3.0])), [2 / 3, 1 / 3, 0.0])
    np.testing.assert_array_equal(gsa_masses(np.array([4.0, 4.0, 4.0, 4.0])), [0.25] * 4)
    np.testing.assert_array_equal(gsa_masses(np.full(4, np.inf)), [0.25] * 4)
    np.testing.assert_allclose(gsa_masses(np.array([1.0, np.inf, 3.0, 2.0])), [2 / 3, 0, 0, 1 / 3])
    np.testing.assert_array_equal(gsa_masses(np.array([2.0, np.inf, 2.0])), [0.5, 0, 0.5])
    assert np.all(np.isfinite(gsa_masses(np.array([-1e308, 1e308, np.inf]))))


def test_reference_masses_sequential_normalisation():
    f = np.array([1.0, 2.0, 3.0])
    best, worst = 1.0, 3.0
    m = [(fi - 0.99 * worst) / (best - worst) for fi in f]
    for i in range(3):  # the code's in-place loop, sum taken anew each step
        m[i] = 5 * m[i] / sum(m)
    np.testing.assert_allclose(reference_masses(f, 0.99, 5.0), m, rtol=1e-14)
    np.testing.assert_array_equal(reference_masses(np.full(4, 7.0), 0.99, 5.0), [1.25] * 4)
    np.testing.assert_array_equal(reference_masses(np.full(2, np.inf), 0.99, 5.0), [2.5, 2.5])
    out = reference_masses(np.array([1.0, np.inf, 3.0]), 0.99, 5.0)
    assert np.all(np.isfinite(out)) and out[1] == 0.0


# ------------------------------------------------------- two-agent updates


def test_pso_two_agent_updates():
    seed, T = 11, 3
    res = minimize(square, [[LOW, HIGH]], "pso", particles=2, iterations=T, rng=seed,
                   record_population=True)
    rng = np.random.default_rng(seed)
    x = init_positions(rng)[:, 0].tolist()
    v = [0.0, 0.0]
    vmax = 0.2 * (HIGH - LOW)
    f = lambda z: (z - 1.0) ** 2  # noqa: E731
    pbest, pcost = list(x), [f(z) for z in x]
    gbest = x[int(np.argmin(pcost))]
    gcost = min(pcost)
    expected = [list(x)]
    for t in (1, 2):
        w = 0.9 - 0.5 * t / T
        r1 = rng.random((2, 1))[:, 0]
        r2 = rng.random((2, 1))[:, 0]
        for i in range(2):
            vi = w * v[i] + 2.0 * r1[i] * (pbest[i] - x[i]) + 2.0 * r2[i] * (gbest - x[i])
            v[i] = min(max(vi, -vmax), vmax)
            x[i] = min(max(x[i] + v[i], LOW), HIGH)
        expected.append(list(x))
        for i in range(2):
            if f(x[i]) < pcost[i]:
                pbest[i], pcost[i] = x[i], f(x[i])
            if f(x[i]) < gcost:
                gbest, gcost = x[i], f(x[i])
    np.testing.assert_allclose(res.population[:, :, 0], expected, rtol=1e-14, atol=1e-14)
    assert res.fun == pytest.approx(gcost, rel=1e-14)


@pytest.mark.parametrize(("T", "kbest"), [(2, 1), (4, 2)])
def test_gsa_two_agent_update_equal_masses_and_kbest(T, kbest):
    # Equal costs -> equal masses 1/2; Kbest at t = 1 is 1 agent for T = 2 and
    # 2 agents for T = 4 (see test_kbest_schedule_two_agents).
    seed = 5
    # Run the first move of a T-iteration schedule (the callback stops after 2).
    res = minimize(lambda X: np.ones(len(X)), [[LOW, HIGH]], "gsa", particles=2, iterations=T,
                   rng=seed, record_population=True, callback=lambda s: s.iteration == 2)
    rng = np.random.default_rng(seed)
    x = init_positions(rng)[:, 0]
    pair = rng.random((2, 2, 1))[:, :, 0]
    vel = rng.random((2, 1))[:, 0]
    G = 100.0 * math.exp(-20.0 * 1 / T)
    R = abs(x[1] - x[0])
    # agent 0 is first among equals in Kbest; agent 1 only when Kbest = 2
    a0 = G * pair[0, 1] * 0.5 * (x[1] - x[0]) / (R + EPS) if kbest == 2 else 0.0
    a1 = G * pair[1, 0] * 0.5 * (x[0] - x[1]) / (R + EPS)
    expected = np.clip([x[0] + vel[0] * 0.0 + a0, x[1] + vel[1] * 0.0 + a1], LOW, HIGH)
    np.testing.assert_allclose(res.population[1, :, 0], expected, rtol=1e-14)


def test_gsa_two_agent_update_distinct_costs():
    seed, T = 9, 2
    res = minimize(square, [[LOW, HIGH]], "gsa", particles=2, iterations=T, rng=seed,
                   record_population=True, G0=3.0)
    rng = np.random.default_rng(seed)
    x = init_positions(rng)[:, 0]
    pair = rng.random((2, 2, 1))[:, :, 0]
    rng.random((2, 1))  # velocity factors multiply v = 0
    b, w = (0, 1) if (x[0] - 1) ** 2 < (x[1] - 1) ** 2 else (1, 0)
    G = 3.0 * math.exp(-20.0 * 1 / T)
    # the best agent has mass 1, the worst 0: only the best pulls, on the worst
    expected = x.copy()
    expected[w] = x[w] + G * pair[w, b] * 1.0 * (x[b] - x[w]) / (abs(x[b] - x[w]) + EPS)
    np.testing.assert_allclose(res.population[1, :, 0], np.clip(expected, LOW, HIGH), rtol=1e-14)


def test_gsa_reference_code_redraws_instead_of_clipping():
    kw = dict(particles=10, iterations=6, rng=0, record_population=True, G0=1e6)
    paper = minimize(square, [[-1, 1]] * 3, "gsa", **kw)
    code = minimize(square, [[-1, 1]] * 3, "gsa", variant="reference_code", **kw)
    assert np.mean(np.abs(paper.population[1:]) == 1.0) > 0.3  # slammed onto the walls
    assert not np.any(np.abs(code.population) == 1.0)  # re-drawn inside


def test_psogsa_paper_two_agent_update():
    seed, T = 21, 2
    res = minimize(square, [[LOW, HIGH]], "psogsa", particles=2, iterations=T, rng=seed,
                   record_population=True)
    rng = np.random.default_rng(seed)
    x = init_positions(rng)[:, 0]
    pair = rng.random((2, 2, 1))[:, :, 0]
    w, r1, r2 = (rng.random((2, 1))[:, 0] for _ in range(3))
    b, k = (0, 1) if (x[0] - 1) ** 2 < (x[1] - 1) ** 2 else (1, 0)
    G = 1.0 * math.exp(-20.0 * 1 / T)
    a = np.zeros(2)
    a[k] = G * pair[k, b] * 1.0 * (x[b] - x[k]) / (abs(x[b] - x[k]) + EPS)
    v = w * 0.0 + 0.5 * r1 * a + 1.5 * r2 * (x[b] - x)
    np.testing.assert_allclose(res.population[1, :, 0], np.clip(x + v, LOW, HIGH), rtol=1e-14)


def test_psogsa_reference_code_two_agent_update():
    seed, T = 4, 2
    res = minimize(square, [[LOW, HIGH]], "psogsa", particles=2, iterations=T, rng=seed,
                   variant="reference_code", record_population=True)
    rng = np.random.default_rng(seed)
    x = init_positions(rng)[:, 0]
    v0 = 0.3 * rng.standard_normal((2, 1))[:, 0]
    pair = rng.random((2, 2, 1))[:, :, 0]
    w, r1, r2 = (rng.random((2, 1))[:, 0] for _ in range(3))
    f = (x - 1.0) ** 2
    best, worst = f.min(), f.max()
    m = [(fi - 0.99 * worst) / (best - worst) for fi in f]
    m[0] = 5 * m[0] / (m[0] + m[1])
    m[1] = 5 * m[1] / (m[0] + m[1])
    G = math.exp(-23.0 * 0 / T)
    a = np.zeros(2)
    for i, k in ((0, 1), (1, 0)):
        force = pair[i, k] * G * m[k] * m[i] * np.sign(x[k] - x[i])
        a[i] = force / m[i]
    gbest = x[int(np.argmin(f))]
    v = w * v0 + 0.5 * r1 * a + 1.5 * r2 * (gbest - x)
    np.testing.assert_allclose(res.population[1, :, 0], np.clip(x + v, LOW, HIGH), rtol=1e-12)
