"""``solver.method: expm``: exact steps where the closed loop is affine (eha/affine.py).

The accuracy of every method against the converged reference, over corners and random gain
sets, is in test_accuracy.py; here: the matrix exponential, the affine model against the
closed loop's right-hand side, and where the exact steps are taken and where they are not.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg

import eha
from eha import affine
from eha.branches import ABOVE, INSIDE, branch_of
from eha.closed_loop import closed_loop_rhs_at_inputs, inputs_at
from eha.controllers import input_gain
from eha.integrator import OK
from eha.linalg import expm
from reference_solution import lsoda_sse

CSMC_OPTIMUM = (1e5, 0.0, 89303.2056, 80.0976507)  # S outside the layer, undamped 50 Hz ringing
MSMC_OPTIMUM = (1000.0, 10000.0, 82022.25049669, 0.0)  # S inside the layer (stiff)


def _method(scenario: eha.Scenario, method: str) -> eha.Scenario:
    return dataclasses.replace(scenario, solver=dataclasses.replace(scenario.solver, method=method))


@pytest.mark.parametrize("scale", [1e-3, 1.0, 30.0, 3e3])
def test_expm_is_scipys(scale):
    rng = np.random.default_rng(5)
    # a stable matrix with a spread of decay rates and an oscillation, like the loop's
    q, _ = np.linalg.qr(rng.normal(size=(10, 10)))
    spectrum = np.diag(-np.logspace(0, 3, 10))
    spectrum[0, 1], spectrum[1, 0] = 300.0, -300.0
    a = q @ spectrum @ q.T * scale / 1e3
    out = np.empty((10, 10))
    assert expm(a, out)
    np.testing.assert_allclose(out, scipy.linalg.expm(a), rtol=0, atol=1e-12 * np.abs(out).max())


def test_expm_of_a_rotation_is_its_closed_form():
    w, t = 316.2, 1e-3 * 7
    out = np.empty((2, 2))
    assert expm(np.array([[0.0, w], [-w, 0.0]]) * t, out)
    c, s = np.cos(w * t), np.sin(w * t)
    np.testing.assert_allclose(out, [[c, s], [-s, c]], rtol=0, atol=1e-14)


def _model_at(controller, gains, t, scenario=eha.Scenario()):
    """The affine model around the trajectory's state at time t, as the integrator builds it."""
    ctrl = eha.make_controller(controller)
    traj = eha.simulate(scenario, ctrl, gains)
    k = int(round(t / scenario.sample_time))
    y = np.array([traj.x1[k], traj.x2[k], traj.x3[k], traj.z[k]])
    p = tuple(scenario.plant.packed())
    c = tuple(ctrl.packed())
    ref, lp = scenario.reference.packed(), scenario.load.packed()
    inputs = inputs_at(t, ref, scenario.disturbance, lp)
    layer = branch_of(traj.S[k], ctrl.phi)
    model = np.empty((10, 10))
    rows = np.empty((5, 10))
    valve_form = np.empty(4)
    propagator = np.empty((10, 10))
    assert affine.affine_model(y, *inputs, ref[3], tuple(gains), c, p, p, scenario.plant.saturation, layer,
                               scenario.sample_time, model, rows, valve_form, propagator)
    return y, inputs, layer, model, rows, valve_form, propagator, (tuple(gains), c, p, ref)


@pytest.mark.parametrize("controller, gains, layer", [("csmc", CSMC_OPTIMUM, ABOVE), ("msmc", MSMC_OPTIMUM, INSIDE)])
def test_the_model_is_the_closed_loop_off_the_limits(controller, gains, layer):
    y, inputs, held, model, rows, valve_form, _, (g, c, p, ref) = _model_at(controller, gains, 1.0)
    assert held == layer
    w = ref[3]
    rng = np.random.default_rng(1)
    out = np.empty(4)
    for _ in range(20):
        # another state and other inputs on the same branches: the model's x', S and D = u_d g
        point = y * (1 + 0.05 * rng.normal(size=4))
        r, r1, r2, r3, load = np.array(inputs) * (1 + 0.05 * rng.normal(size=5))
        u_d, S = closed_loop_rhs_at_inputs(point, r, r1, r2, r3, load, g, c, p, p, 10.0, out, held, INSIDE)
        Y = np.empty(10)
        affine.augmented_state(point, r, r1, r2, r3, load, w, Y)
        np.testing.assert_allclose(model[:4] @ Y, out, rtol=1e-9, atol=1e-9 * np.abs(out).max())
        assert rows[affine.S_ROW] @ Y == pytest.approx(S, rel=1e-9, abs=1e-9)
        g_x3, _ = input_gain(point[2], u_d, p, c[3])
        assert rows[affine.D_ROW] @ Y == pytest.approx(u_d * g_x3, rel=1e-9)
        # the reference's rows are its filter: r''' = w^3 (q - r) - 3 w^2 r' - 3 w r''
        assert (model[affine.R2] @ Y) == pytest.approx(r3, rel=1e-9, abs=1e-9)
        # the valve's g^2 is affine in x3
        side = 0 if u_d >= 0 else 2
        assert valve_form[side] + valve_form[side + 1] * point[2] == pytest.approx(g_x3 ** 2, rel=1e-12)


def test_a_step_is_the_exponential_of_the_model():
    _, _, _, model, _, _, propagator, _ = _model_at("csmc", CSMC_OPTIMUM, 1.0)
    np.testing.assert_allclose(propagator, scipy.linalg.expm(model * 1e-3), rtol=0, atol=1e-11 * np.abs(propagator).max())


def test_exact_steps_at_the_ringing_optimum_are_closer_to_the_converged_solution():
    scenario = eha.Scenario()
    reference, _ = lsoda_sse(scenario, "csmc", CSMC_OPTIMUM)
    auto = eha.sse_batch(_method(scenario, "auto"), "csmc", [CSMC_OPTIMUM])
    exact = eha.sse_batch(_method(scenario, "expm"), "csmc", [CSMC_OPTIMUM])
    # one exact step per sample after the first 50 ms, where the valve saturates
    assert exact.n_steps[0] < 1.05 * scenario.n_samples
    assert abs(exact.sse[0] / reference - 1) < 3e-5 < abs(auto.sse[0] / reference - 1)


@pytest.mark.parametrize("change, controller", [
    ({"reference": eha.Sine()}, eha.CSMC()),
    ({"load": eha.LoadProfile(kind="sine", amplitude=2000.0)}, eha.CSMC()),
    ({"model_plant": eha.PlantParams(Pa=2000.0)}, eha.CSMC()),  # the law's square root is not the plant's
    # a floor of Pa - x3 above the load pressure's reach: the law's input gain is then not the valve's
    ({}, eha.CSMC(pressure_floor=1500.0)),
], ids=["sine-reference", "sine-load", "model-Pa", "pressure-floor"])
def test_where_the_loop_is_not_affine_expm_is_auto(change, controller):
    scenario = eha.Scenario(**change)
    gains = np.array([CSMC_OPTIMUM, (1e4, 500.0, 1e5, 500.0)])
    auto = eha.sse_batch(_method(scenario, "auto"), controller, gains)
    exact = eha.sse_batch(_method(scenario, "expm"), controller, gains)
    np.testing.assert_array_equal(exact.sse, auto.sse)
    np.testing.assert_array_equal(exact.n_steps, auto.n_steps)


_CHANGES = [
    {"load": eha.LoadProfile(kind="step", step=-4000.0, step_time=4.0)},  # on the sample grid
    {"load": eha.LoadProfile(kind="step", step=3000.0, step_time=3.0004)},  # between two samples
    {"reference": eha.FilteredStep(amplitude=0.5, time=0.5)},
    {"plant": eha.PlantParams(valve_flow="symmetric")},
    {"plant": eha.PlantParams(u_max=None)},
    {"model_plant": eha.PlantParams(m=0.4, kc=3e-4)},  # uncertain, but with the plant's square root
    {"sample_time": 2.5e-3, "duration": 7.5},  # exact steps of a third of a sample
]
_GAINS = [("csmc", CSMC_OPTIMUM), ("msmc", MSMC_OPTIMUM), ("msmc", (300.0, 3000.0, 200.0, 100.0))]


@pytest.mark.parametrize("change, controller, gains", [
    (change, controller, gains) for change in _CHANGES for controller, gains in _GAINS
    # without a valve limit the CSMC's optimum starts with a demand of thousands of volts,
    # and the converged reference (LSODA at rtol 1e-10) takes minutes
    if not (controller == "csmc" and change.get("plant", eha.PlantParams()).u_max is None)])
def test_exact_steps_across_breakpoints_valves_and_models(change, controller, gains):
    scenario = _method(eha.Scenario(**change), "expm")
    reference, _ = lsoda_sse(scenario, controller, gains)
    result = eha.sse_batch(scenario, controller, [gains])
    assert result.status[0] == OK
    assert result.sse[0] == pytest.approx(reference, rel=2e-4)
    # most of the run in exact steps: about one a grid point
    grid = scenario.n_samples * int(np.ceil(scenario.sample_time / affine.AFFINE_STEP - 1e-9))
    assert result.n_steps[0] < 1.5 * grid


def test_the_exact_steps_stop_before_the_valve_saturates_again():
    # a CSMC whose valve saturates now and then until about 2.4 s (1367 samples after 0.5 s):
    # the run leaves the exact steps each time, and its SSE stays that of the converged solution
    gains = (653.4, 663.9, 312637.1, 357.8)
    scenario = eha.Scenario()
    traj = eha.simulate(_method(scenario, "expm"), "csmc", gains)
    saturated = np.abs(traj.u_demand) >= scenario.plant.u_max
    assert saturated[traj.t > 0.5].any()
    reference, _ = lsoda_sse(scenario, "csmc", gains)
    assert traj.sse == pytest.approx(reference, rel=2e-4)


@pytest.mark.parametrize("m0, m1, d0, d1, stays", [
    (1.0, 1.0, 0.0, 0.0, True),
    (1.0, 2.0, 1e3, 1e3, True),  # rising
    (1.0, 1.0, -4e3, 4e3, False),  # dips to 0 mid-step (h = 1 ms: 1 - 1e-3 * 4e3 / 4 = 0)
    (1.0, 1.0, -3e3, 3e3, True),  # dips to 0.25
    (1.0, -1e-9, 0.0, 0.0, False),  # ends past the limit
])
def test_a_margin_stays_positive_by_its_cubic(m0, m1, d0, d1, stays):
    assert affine._stays_positive(m0, m1, d0, d1, 1e-3) == stays


@pytest.mark.parametrize("controller", [
    eha.MSMC(disturbance_feedforward=False),  # the load is then a mismatch the loop carries
    eha.MSMC(load_estimate_factor=0.5),
    eha.CSMC(disturbance_feedforward=True),
    eha.CSMC(phi=10.0),
    eha.MSMC(phi=0.1),
], ids=["msmc-no-feedforward", "msmc-half-estimate", "csmc-feedforward", "csmc-phi10", "msmc-phi0.1"])
def test_exact_steps_for_the_controllers_settings(controller):
    scenario = _method(eha.Scenario(), "expm")
    b = controller.bounds_array()
    gains = b[:, 0] + np.random.default_rng(7).random((3, 4)) * (b[:, 1] - b[:, 0])
    result = eha.sse_batch(scenario, controller, gains)
    for g, value in zip(gains, result.sse):
        reference, _ = lsoda_sse(scenario, controller, g)
        assert value == pytest.approx(reference, rel=5e-4)


_LAST_SAMPLE = """
import eha
for name in ("csmc", "msmc"):
    scenario = eha.Scenario(duration=2e-3, disturbance=0.0)  # affine from the start
    gains = eha.make_controller(name).bounds_array().mean(axis=1)
    trajectory = eha.simulate(scenario, name, gains)
    print(repr(trajectory.sse), repr(eha.sse(scenario, name, gains)), trajectory.status)
"""


def test_no_exact_step_after_the_last_sample():
    # the numerical steps that score the last sample on the grid point they aimed at left the
    # exact phase one sample past the arrays' end (a heap corruption compiled, an IndexError
    # interpreted): as Python, every index is checked
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, "-c", _LAST_SAMPLE], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for line, name in zip(proc.stdout.splitlines(), ("csmc", "msmc"), strict=True):
        simulated, scored, status = line.split()
        assert status == "ok" and float(simulated) == float(scored)
        gains = eha.make_controller(name).bounds_array().mean(axis=1)
        auto = eha.Scenario(duration=2e-3, disturbance=0.0, solver=eha.SolverSettings(method="auto"))
        # both at rounding level: the run is 2 ms long
        assert float(simulated) == pytest.approx(eha.sse(auto, name, gains), rel=1e-3, abs=1e-12)


def test_expm_is_the_default():
    # since 0.4.0: a default scenario takes the exact steps, the same run as method expm's
    assert eha.SolverSettings().method == "expm"
    gains = np.array([[625.0, 8972.0, 77568.0, 225.0]])
    runs = {method: eha.sse_batch(eha.Scenario(duration=1.0, solver=eha.SolverSettings(method=method)), "msmc", gains)
            for method in ("expm", "auto")}
    default = eha.sse_batch(eha.Scenario(duration=1.0), "msmc", gains)
    assert default.sse[0] == runs["expm"].sse[0] and default.n_steps[0] == runs["expm"].n_steps[0]
    assert default.n_steps[0] != runs["auto"].n_steps[0]
