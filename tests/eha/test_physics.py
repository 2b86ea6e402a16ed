"""Physics of the model against closed forms and independent numerical integrations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import eha
from eha.plant import plant_derivatives

PLANT = eha.PlantParams()
P = PLANT.packed()


def open_loop(u: float, load: float, t_end: float, x0=(0.0, 0.0, 0.0)) -> np.ndarray:
    def rhs(t, x):
        return plant_derivatives(x[0], x[1], x[2], u, load, P)

    sol = solve_ivp(rhs, (0.0, t_end), list(x0), method="Radau", rtol=1e-11, atol=1e-12)
    assert sol.success
    return sol.y[:, -1]


def test_orifice_constant_from_table_one():
    # c = cd w sqrt(2/rho) with Table I values
    assert PLANT.c == pytest.approx(0.63 * 0.05 * math.sqrt(2 / 8.87e-7), rel=1e-15)
    assert PLANT.c == pytest.approx(47.3, abs=0.05)


def test_open_loop_plant_at_rest_stays_at_rest():
    assert plant_derivatives(0.0, 0.0, 0.0, 0.0, 0.0, P) == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(open_loop(0.0, 0.0, 5.0), [0.0, 0.0, 0.0])


@pytest.mark.parametrize("u, load", [(0.5, 0.0), (0.2, 10500.0), (2.0, 2500.0)])
def test_constant_valve_input_reaches_the_closed_form_steady_state(u, load):
    # x2 = 0, kl x3 = c kv u sqrt((Pa - x3)/2), k x1 = s x3 - F_L: a quadratic in x3.
    b = (PLANT.c * PLANT.kv * u) ** 2 / 2
    x3 = (-b + math.sqrt(b * b + 4 * PLANT.kl**2 * b * PLANT.Pa)) / (2 * PLANT.kl**2)
    x1 = (PLANT.s * x3 - load) / PLANT.k
    # moving the spring needs flow through the leakage: the slow pole is about
    # (s^2/k) / kl = 42 s, so 2000 s is dozens of time constants
    final = open_loop(u, load, 2000.0)
    np.testing.assert_allclose(final, [x1, 0.0, x3], rtol=1e-7, atol=1e-7)


def filter_ode_reference(ref: eha.ShapedSquareWave, t: np.ndarray) -> np.ndarray:
    """The square wave through w^3/(s + w)^3 by numerical integration, edge to edge."""
    w = ref.omega

    def rhs(_t, y, q):
        r, r1, r2 = y
        return [r1, r2, w**3 * (q - r) - 3 * w**2 * r1 - 3 * w * r2]

    out = np.empty((t.size, 4))
    y = np.zeros(3)
    edges = list(ref.breakpoints(t[-1] + 1e-9)) + [t[-1] + 1e-9]
    for j, (t0, t1) in enumerate(zip(edges[:-1], edges[1:])):
        q = ref.amplitude if j % 2 == 0 else 0.0
        mask = (t >= t0) & (t < t1)
        sol = solve_ivp(rhs, (t0, t1), y, args=(q,), t_eval=t[mask], rtol=1e-12, atol=1e-14,
                        method="DOP853")
        out[mask, :3] = sol.y.T
        out[mask, 3] = w**3 * (q - sol.y[0]) - 3 * w**2 * sol.y[1] - 3 * w * sol.y[2]
        y = solve_ivp(rhs, (t0, t1), y, args=(q,), rtol=1e-12, atol=1e-14, method="DOP853").y[:, -1]
    return out


def test_shaped_square_wave_matches_its_filter_integrated_numerically():
    ref = eha.ShapedSquareWave()
    t = np.arange(0, 8000) * 1e-3
    closed = eha.evaluate_reference(ref, t)
    numeric = filter_ode_reference(ref, t)
    scale = np.array([1.0, ref.omega, ref.omega**2, ref.omega**3])
    np.testing.assert_allclose(closed / scale, numeric / scale, atol=1e-9)
    # high first, then low: the square wave is A for (t mod P) < P/2
    assert closed[1999, 0] == pytest.approx(1.0, abs=1e-9)
    assert closed[3999, 0] == pytest.approx(0.0, abs=1e-9)


def test_sine_reference_derivatives_are_exact():
    ref = eha.Sine(amplitude=0.5, period=2.0)
    t = np.linspace(0, 4, 101)
    values = eha.evaluate_reference(ref, t)
    wn = math.pi
    np.testing.assert_allclose(values[:, 0], 0.5 * np.sin(wn * t), atol=1e-15)
    np.testing.assert_allclose(values[:, 1], 0.5 * wn * np.cos(wn * t), atol=1e-14)
    np.testing.assert_allclose(values[:, 3], -0.5 * wn**3 * np.cos(wn * t), atol=1e-13)


def test_msmc_integral_action_removes_the_steady_state_error_under_load():
    scenario = eha.Scenario(reference=eha.FilteredStep(amplitude=1.0), disturbance=10500.0)
    traj = eha.simulate(scenario, "msmc", [500.0, 5000.0, 5e4, 500.0])
    assert traj.status == "ok"
    assert abs(traj.e[-1]) < 1e-6
    assert abs(traj.e[-1000:]).max() < 1e-5
    # the integral state holds the pressure that carries the load: S = 0 gives c2 z = -(x2 + x3)
    assert traj.x3[-1] == pytest.approx((PLANT.k * 1.0 + 10500.0) / PLANT.s, rel=1e-5)


@pytest.mark.parametrize("gains", [(5e4, 500.0, 5e5, 500.0), (1e5, 1e3, 1e6, 1e3), (2e4, 100.0, 1e3, 10.0)])
def test_csmc_without_feedforward_keeps_the_offset_its_surface_predicts(gains):
    c1, c2, Q, K = gains
    load = 10500.0
    scenario = eha.Scenario(reference=eha.FilteredStep(amplitude=1.0), disturbance=load)
    traj = eha.simulate(scenario, "csmc", list(gains))
    assert traj.status == "ok"
    # At rest the control law balances -Q sat(S/phi) - K S - c2 e3 + (f/m) a = 0 with the
    # model acceleration a = F_L/m (the load it ignores), so S solves
    # Q sat(S) + K S = -(c2 - f/m) F_L/m, and e1 = (S - F_L/m)/c1 from S = e3 + c1 e1.
    m, f = PLANT.m, PLANT.f
    rhs = -(c2 - f / m) * load / m
    s_ss = rhs / (Q + K) if abs(rhs) <= Q + K else (rhs - math.copysign(Q, rhs)) / K
    expected = (s_ss - load / m) / c1
    assert traj.e[-1] == pytest.approx(expected, rel=1e-4)
    assert traj.S[-1] == pytest.approx(s_ss, rel=1e-4, abs=1e-6)


def test_valve_saturation_limits_the_applied_input():
    traj = eha.simulate(eha.Scenario(), "msmc", [1000.0, 10000.0, 87333.51, 0.0])
    assert np.all(np.abs(traj.u) <= 10.0)
    assert np.any(np.abs(traj.u_demand) > 10.0)  # the load step at t = 0 saturates the valve
    unsaturated = eha.simulate(eha.Scenario(plant=eha.PlantParams(u_max=None)), "msmc",
                               [1000.0, 10000.0, 87333.51, 0.0])
    np.testing.assert_array_equal(unsaturated.u, unsaturated.u_demand)
