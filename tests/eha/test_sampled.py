"""Sampled-data control against an independent simulation of its definition, the hold, the
convergence to the continuous loop, and the checks of the controller's sample time."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import eha
from reference_solution import sampled_reference_sse

TOLERANCE = 1e-3  # relative SSE error allowed against the reference (0.1 %)
# Gains that a 1 kHz controller can realise (Q Tc / phi and K Tc below 2: no chattering across
# the boundary layer), one moderate and one aggressive set per controller.
GAINS = {
    "msmc": [[300.0, 3000.0, 200.0, 100.0], [2e4, 1e6, 1.0, 400.0]],
    "csmc": [[3e5, 1000.0, 100.0, 300.0], [1e6, 10.0, 1.0, 90.0]],
}
# Everywhere below: the moderate MSMC set above rings on the perturbed plant without load (SSE
# 3906), where its SSE is ill-conditioned (two converged references, odeint at rtol 1e-10 and
# 1e-12, differ by 6e-4), so the matrix uses a better damped one.
WELL_DAMPED = {"msmc": [[1000.0, 1e4, 500.0, 300.0], GAINS["msmc"][1]], "csmc": GAINS["csmc"]}
PERTURBED = eha.PlantParams(m=0.36, f=24.0, k=1100.0, kl=2.8e-3, kc=2.2e-4, Pa=1900.0, kv=0.0185)


def _case(controller: str, tc: float, load: float, feedforward: bool, plant: eha.PlantParams | None):
    scenario = eha.Scenario(disturbance=load)
    if plant is not None:  # the controller keeps the nominal model
        scenario = dataclasses.replace(scenario, plant=plant, model_plant=eha.PlantParams())
    ctrl = eha.CONTROLLERS[controller](sample_time=tc, disturbance_feedforward=feedforward)
    return scenario, ctrl


def _check(scenario, ctrl, gains):
    ours = eha.sse_batch(scenario, ctrl, np.array(gains))
    assert np.all(ours.status == 0), ours.status
    for g, value in zip(gains, ours.sse):
        reference = sampled_reference_sse(scenario, ctrl, g)
        assert value == pytest.approx(reference, rel=TOLERANCE), (ctrl, g, value, reference)


@pytest.mark.parametrize("controller", ["msmc", "csmc"])
def test_sampled_matches_its_definition(controller):
    scenario, ctrl = _case(controller, 1e-3, 10500.0, controller == "msmc", None)
    _check(scenario, ctrl, GAINS[controller])


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["msmc", "csmc"])
@pytest.mark.parametrize("tc", [1e-3, 5e-4])
@pytest.mark.parametrize("load", [0.0, 5000.0, 10500.0])
@pytest.mark.parametrize("feedforward", [True, False])
@pytest.mark.parametrize("perturbed", [False, True])
def test_sampled_matches_its_definition_everywhere(controller, tc, load, feedforward, perturbed):
    scenario, ctrl = _case(controller, tc, load, feedforward, PERTURBED if perturbed else None)
    _check(scenario, ctrl, WELL_DAMPED[controller])


def test_sampled_with_load_profiles_and_estimate_matches_its_definition():
    for load in (eha.LoadProfile("step", step=-4000.0, step_time=3.0005),
                 eha.LoadProfile("sine", amplitude=3000.0, period=2.0)):
        scenario, ctrl = _case("msmc", 1e-3, 10500.0, True, PERTURBED)
        scenario = dataclasses.replace(scenario, load=load)
        _check(scenario, dataclasses.replace(ctrl, load_estimate_factor=0.8), GAINS["msmc"][:1])


@pytest.mark.parametrize("controller", ["msmc", "csmc"])
def test_sse_converges_to_the_continuous_loop_as_the_sample_time_shrinks(controller):
    gains = np.array(GAINS[controller][0])
    scenario = eha.Scenario()
    continuous = eha.sse(scenario, controller, gains)
    sample_times = 2e-3 / 2.0 ** np.arange(7)  # 2 ms down to 31 us
    errors = [abs(eha.sse(scenario, eha.CONTROLLERS[controller](sample_time=tc), gains) - continuous)
              for tc in sample_times]
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    # about first order in Tc (a zero-order hold and a forward-Euler integral): 64 times
    # shorter samples, at least 16 times closer
    assert errors[-1] < errors[0] / 16, errors
    assert errors[-1] < 0.02 * continuous, errors


def test_input_is_held_between_controller_samples():
    scenario = eha.Scenario()
    traj = eha.simulate(scenario, eha.MSMC(sample_time=5e-3), GAINS["msmc"][0])
    assert traj.status == "ok"
    held = np.repeat(traj.u[::5], 5)[: traj.u.size]
    np.testing.assert_array_equal(traj.u, held)
    assert np.count_nonzero(np.diff(traj.u)) > 100  # it does change, at the samples
    np.testing.assert_array_equal(traj.u_demand, np.repeat(traj.u_demand[::5], 5)[: traj.u.size])
    assert traj.sse == pytest.approx(float(np.sum(traj.e ** 2)), rel=1e-12)
    assert traj.sse == eha.sse(scenario, eha.MSMC(sample_time=5e-3), np.array(GAINS["msmc"][0]))


def test_held_input_is_the_law_at_the_sample():
    scenario = eha.Scenario()
    ctrl = eha.MSMC(sample_time=1e-3)
    traj = eha.simulate(scenario, ctrl, GAINS["msmc"][0])
    # at a sample the held demand is the law on the sampled states and the controller's z_k
    continuous_law = eha.simulate(scenario, eha.MSMC(), GAINS["msmc"][0])
    assert not np.array_equal(traj.u, continuous_law.u)
    from eha.controllers import control_law

    ref = eha.evaluate_reference(scenario.reference, traj.t)
    for j in (0, 1, 250, 4000, 7999):
        u_d, S = control_law.py_func(traj.x1[j], traj.x2[j], traj.x3[j], traj.z[j], *ref[j], np.array(GAINS["msmc"][0]),
                                     ctrl.packed(), scenario.disturbance, scenario.plant.packed())
        assert traj.u_demand[j] == pytest.approx(u_d, rel=1e-12, abs=1e-12)
        assert traj.S[j] == pytest.approx(S, rel=1e-12, abs=1e-9)
    # z_{k+1} = z_k + Tc e_k
    np.testing.assert_allclose(np.diff(traj.z), 1e-3 * traj.e[:-1], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("bad, message", [
    (0.0, "controller.sample_time must be a finite number of seconds > 0"),
    (-1e-3, "controller.sample_time must be a finite number of seconds > 0"),
    (float("nan"), "controller.sample_time must be a finite number of seconds > 0"),
])
def test_bad_sample_time_is_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        eha.MSMC(sample_time=bad)


def test_sample_time_longer_than_the_run_is_refused():
    with pytest.raises(ValueError, match=r"controller.sample_time must be <= duration \(8.0 s\)"):
        eha.sse(eha.Scenario(), eha.MSMC(sample_time=9.0), np.array(GAINS["msmc"][0]))


def test_bad_load_estimate_factor_is_refused():
    with pytest.raises(ValueError, match="controller.load_estimate_factor must be a finite number >= 0"):
        eha.MSMC(load_estimate_factor=float("nan"))
