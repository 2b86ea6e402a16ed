"""Plant ensembles, load profiles, load knowledge and the controller's model: exact
reductions to the nominal loop, the design's properties, and accuracy against LSODA."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import eha
from reference_solution import lsoda_sse

GAINS = {"msmc": np.array([600.0, 8000.0, 5e4, 600.0]), "csmc": np.array([6e4, 700.0, 5e5, 400.0])}
WIDE = {name: 0.2 for name in eha.UNCERTAIN_PARAMETERS}


@pytest.mark.parametrize("sample_time", [None, 1e-3])
def test_zero_width_ensemble_gives_the_nominal_sse_bit_for_bit(sample_time):
    scenario = eha.Scenario()
    ctrl = eha.MSMC(sample_time=sample_time)
    members = eha.PlantEnsemble(n_plants=3).draw(scenario.plant, scenario.disturbance)
    assert all(p == scenario.plant for p in members.plants)
    batch = eha.sse_ensemble(scenario, ctrl, np.vstack([GAINS["msmc"]] * 2), members)
    assert batch.sse.shape == (2, 3)
    assert np.all(batch.sse == eha.sse(scenario, ctrl, GAINS["msmc"]))


def test_ensemble_batch_equals_single_runs_on_each_member():
    scenario = eha.Scenario()
    members = eha.PlantEnsemble(n_plants=4, spread=WIDE, load=(0.0, 15000.0), seed=5).draw(
        scenario.plant, scenario.disturbance)
    gains = np.vstack([GAINS["csmc"], GAINS["csmc"] * 1.5])
    batch = eha.sse_ensemble(scenario, "csmc", gains, members)
    for j, (plant, load) in enumerate(zip(members.plants, members.loads)):
        one = dataclasses.replace(scenario, plant=plant, disturbance=float(load), model_plant=scenario.plant)
        np.testing.assert_array_equal(batch.sse[:, j], eha.sse(one, "csmc", gains))


def test_same_seed_same_plants_and_a_latin_hypercube_design():
    design = eha.PlantEnsemble(n_plants=16, spread=WIDE, load=(0.0, 15000.0), seed=3)
    a = design.draw(eha.PlantParams(), 10500.0)
    b = design.draw(eha.PlantParams(), 10500.0)
    assert a.digest() == b.digest()
    assert dataclasses.replace(design, seed=4).draw(eha.PlantParams(), 10500.0).digest() != a.digest()
    u = design.unit_samples()
    # one draw per stratum [i/n, (i+1)/n) in every dimension: what a Latin hypercube is
    for column in u.T:
        np.testing.assert_array_equal(np.sort(np.floor(column * 16)), np.arange(16))
    nominal = eha.PlantParams()
    for name in eha.UNCERTAIN_PARAMETERS:
        values = np.array([getattr(p, name) for p in a.plants]) / getattr(nominal, name)
        assert np.all(np.abs(values - 1.0) <= 0.2 + 1e-12) and np.ptp(values) > 0.2
    assert np.all((a.loads >= 0.0) & (a.loads <= 15000.0))
    # a parameter without width keeps the nominal value exactly; the others are the same draws
    narrow = dataclasses.replace(design, spread={k: v for k, v in WIDE.items() if k != "kv"}).draw(nominal, 10500.0)
    assert all(p.kv == nominal.kv for p in narrow.plants)
    assert [p.m for p in narrow.plants] == [p.m for p in a.plants]


@pytest.mark.parametrize("kwargs, message", [
    ({"n_plants": 0}, "ensemble.n_plants must be an integer >= 1"),
    ({"spread": {"rho": 0.1}}, r"ensemble.spread has unknown parameters \['rho'\]"),
    ({"spread": {"m": 1.5}}, "ensemble.spread.m must be a relative half-width in"),
    ({"load": (5.0, 1.0)}, "ensemble.load must be"),
    ({"method": "grid"}, r"ensemble.method must be one of \['lhs', 'sobol'\]"),
])
def test_bad_ensembles_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        eha.PlantEnsemble(**kwargs)


def test_load_knowledge_reduces_exactly():
    scenario, g = eha.Scenario(), GAINS["msmc"]
    default = eha.sse(scenario, "msmc", g)
    assert eha.sse(scenario, eha.MSMC(load_estimate_factor=1.0), g) == default
    blind = eha.sse(scenario, eha.MSMC(disturbance_feedforward=False), g)
    assert eha.sse(scenario, eha.MSMC(load_estimate_factor=0.0), g) == blind
    assert eha.sse(scenario, eha.MSMC(load_estimate_factor=0.8), g) not in (default, blind)
    # a model equal to the plant is the plant
    assert eha.sse(dataclasses.replace(scenario, model_plant=eha.PlantParams()), "msmc", g) == default


def test_a_step_of_zero_is_the_constant_load():
    scenario, g = eha.Scenario(), GAINS["csmc"]
    zero = dataclasses.replace(scenario, load=eha.LoadProfile("step", step=0.0))
    assert eha.sse(zero, "csmc", g) == eha.sse(scenario, "csmc", g)


@pytest.mark.parametrize("controller", ["msmc", "csmc"])
@pytest.mark.parametrize("load", [eha.LoadProfile("step", step=-6000.0, step_time=3.3),
                                  eha.LoadProfile("sine", amplitude=4000.0, period=3.0)],
                         ids=["step", "sine"])
def test_load_profiles_and_model_mismatch_match_lsoda(controller, load):
    plant = eha.PlantParams(m=0.36, f=24.0, k=1100.0, kl=2.8e-3, kc=2.2e-4, Pa=1900.0, kv=0.0185)
    scenario = eha.Scenario(load=load, plant=plant, model_plant=eha.PlantParams())
    ours = eha.sse_batch(scenario, controller, GAINS[controller][None])
    assert ours.status[0] == 0
    reference, _ = lsoda_sse(scenario, controller, GAINS[controller])
    assert ours.sse[0] == pytest.approx(reference, rel=1e-3)


def test_load_profile_is_felt_by_the_plant():
    scenario, g = eha.Scenario(), GAINS["msmc"]
    step = eha.simulate(dataclasses.replace(scenario, load=eha.LoadProfile("step", step=5000.0, step_time=4.5)),
                        eha.MSMC(disturbance_feedforward=False), g)
    const = eha.simulate(scenario, eha.MSMC(disturbance_feedforward=False), g)
    before = step.t < 4.5
    # the same loop until the step (up to the integrator ending a step at 4.5 s)
    np.testing.assert_allclose(step.x1[before], const.x1[before], rtol=0, atol=1e-8)
    assert np.max(np.abs(step.x1[~before] - const.x1[~before])) > 1e-4


@pytest.mark.parametrize("kwargs, message", [
    ({"kind": "ramp"}, r"load.kind must be one of \['constant', 'step', 'sine'\]"),
    ({"kind": "sine", "period": 0.0}, "load.period must be a finite time > 0 s"),
    ({"kind": "step", "step": float("nan")}, "load.step must be a finite force"),
])
def test_bad_load_profiles_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        eha.LoadProfile(**kwargs)


def test_symmetric_valve_retracts_through_supply_plus_load_pressure():
    from eha.plant import plant_derivatives

    paper, sym = eha.PlantParams(), eha.PlantParams(valve_flow="symmetric")
    x2, x3 = 2.0, 500.0
    for plant, u, drop in ((sym, 3.0, paper.Pa - x3), (sym, -3.0, paper.Pa + x3), (paper, -3.0, paper.Pa - x3)):
        expected = (-(paper.s / paper.kc) * x2 - (paper.kl / paper.kc) * x3
                    + (paper.c / paper.kc) * np.sqrt(drop / 2.0) * paper.kv * u)  # eq. (3)
        assert plant_derivatives(0.1, x2, x3, u, 100.0, plant.packed())[2] == pytest.approx(expected, rel=1e-14)
    with pytest.raises(ValueError, match=r"plant.valve_flow must be one of \['paper', 'symmetric'\]"):
        eha.PlantParams(valve_flow="spool")


@pytest.mark.parametrize("controller", ["msmc", "csmc"])
def test_symmetric_valve_matches_lsoda_and_its_sampled_definition(controller):
    from reference_solution import sampled_reference_sse

    scenario = eha.Scenario(plant=eha.PlantParams(valve_flow="symmetric"), disturbance=5000.0)
    ours = eha.sse_batch(scenario, controller, GAINS[controller][None])
    assert ours.status[0] == 0
    assert ours.sse[0] != eha.sse(eha.Scenario(disturbance=5000.0), controller, GAINS[controller])
    assert ours.sse[0] == pytest.approx(lsoda_sse(scenario, controller, GAINS[controller])[0], rel=1e-3)
    gains = {"msmc": [300.0, 3000.0, 200.0, 100.0], "csmc": [3e5, 1000.0, 100.0, 300.0]}[controller]
    digital = eha.CONTROLLERS[controller](sample_time=1e-3)
    assert eha.sse(scenario, digital, np.array(gains)) == pytest.approx(
        sampled_reference_sse(scenario, digital, gains), rel=1e-3)
