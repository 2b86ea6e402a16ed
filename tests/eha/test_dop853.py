"""``solver.method: auto`` (the default): DOP853's tableau, and where the integrator takes its steps.

The accuracy of both methods against the converged reference is in test_accuracy.py.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate._ivp import dop853_coefficients as scipy_dop853

import eha
from eha import dop853
from reference_solution import lsoda_sse

# The optima PSO finds at (25, 50) in the paper's boxes (benchmarks/bench_simulator.py): the
# CSMC's on c1's bound with c2 = 0, where S stays outside the boundary layer and the error
# rings at sqrt(c1) = 316 rad/s for the whole run; the MSMC's inside the layer (stiff).
CSMC_OPTIMUM = (1e5, 0.0, 89303.2056, 80.0976507)
MSMC_OPTIMUM = (1000.0, 10000.0, 82022.25049669, 0.0)


def _auto(scenario: eha.Scenario, **solver) -> eha.Scenario:
    return dataclasses.replace(scenario, solver=dataclasses.replace(scenario.solver, method="auto", **solver))


def _rodas(scenario: eha.Scenario) -> eha.Scenario:
    return dataclasses.replace(scenario, solver=dataclasses.replace(scenario.solver, method="rodas"))


@pytest.mark.parametrize("name", ["A", "B", "C", "E3", "E5", "D"])
def test_tableau_is_scipys(name):
    np.testing.assert_array_equal(getattr(dop853, name), getattr(scipy_dop853, name))


def test_tableau_has_order_8_on_a_linear_problem():
    # y' = lambda y: one step is the stability polynomial, which agrees with exp(z) to order 8
    z = -0.3
    a, b = dop853.A[:dop853.N_STAGES, :dop853.N_STAGES], dop853.B
    k = np.linalg.solve(np.eye(dop853.N_STAGES) - z * a, z * np.ones(dop853.N_STAGES))
    assert 1.0 + b @ k == pytest.approx(np.exp(z), abs=10 * abs(z) ** 9 / 362880)


def test_the_ringing_csmc_optimum_takes_fewer_steps_and_keeps_its_accuracy():
    scenario = eha.Scenario()
    reference, _ = lsoda_sse(scenario, "csmc", CSMC_OPTIMUM)
    rodas = eha.sse_batch(_rodas(scenario), "csmc", [CSMC_OPTIMUM])
    auto = eha.sse_batch(_auto(scenario), "csmc", [CSMC_OPTIMUM])
    assert auto.n_steps[0] < 0.4 * rodas.n_steps[0]
    assert auto.sse[0] == pytest.approx(reference, rel=3e-4)


def test_inside_the_boundary_layer_the_steps_stay_rodas():
    # the stiff MSMC optimum: an explicit method would need about 100,000 steps there
    scenario = eha.Scenario()
    rodas = eha.sse_batch(_rodas(scenario), "msmc", [MSMC_OPTIMUM])
    auto = eha.sse_batch(_auto(scenario), "msmc", [MSMC_OPTIMUM])
    assert auto.n_steps[0] < 1.2 * rodas.n_steps[0]
    assert auto.sse[0] == pytest.approx(rodas.sse[0], rel=3e-4)


def test_dense_output_gives_every_state_at_the_samples():
    # the trajectory's samples after DOP853 steps come from its 7th-order dense output: at the
    # ringing optimum they match the same run under tight tolerances sample by sample
    scenario = eha.Scenario(duration=1.0)
    tight = dataclasses.replace(scenario, solver=eha.SolverSettings(rtol=1e-9, atol=(1e-11, 1e-10, 1e-7, 1e-13),
                                                                   max_steps=2_000_000, method="rodas"))
    auto = eha.simulate(_auto(scenario), "csmc", CSMC_OPTIMUM)
    converged = eha.simulate(tight, "csmc", CSMC_OPTIMUM)
    assert auto.n_steps < 0.5 * eha.simulate(_rodas(scenario), "csmc", CSMC_OPTIMUM).n_steps
    for name, scale in (("x1", 1.0), ("x2", 30.0), ("x3", 2000.0), ("z", 1.0)):
        np.testing.assert_allclose(getattr(auto, name), getattr(converged, name), rtol=0, atol=2e-4 * scale,
                                   err_msg=name)
    assert auto.sse == pytest.approx(converged.sse, rel=1e-3)


def test_the_explicit_tolerance_is_the_one_that_matters_at_the_ringing_optimum():
    scenario = eha.Scenario()
    reference, _ = lsoda_sse(scenario, "csmc", CSMC_OPTIMUM)
    errors = [abs(eha.sse(_auto(scenario, explicit_rtol=tol), "csmc", CSMC_OPTIMUM) / reference - 1.0)
              for tol in (1e-4, 1e-6, 1e-8)]
    assert errors[0] > 1e-3 > errors[1] > errors[2]


def test_a_bad_method_is_named_with_the_choices():
    with pytest.raises(ValueError, match=r"solver.method must be one of rodas, auto, expm, got 'dop'"):
        eha.SolverSettings(method="dop")
    with pytest.raises(ValueError, match=r"solver.explicit_rtol must be in \(0, 1\)"):
        eha.SolverSettings(explicit_rtol=0.0)


def test_every_method_runs_interpreted_as_compiled():
    # NUMBA_DISABLE_JIT=1 (debugging, and benchmarks/bench_simulator.py's plain-Python baseline)
    # runs the kernels as Python: integrate_auto and integrate_expm, variants of integrate's function, too
    code = """
import dataclasses, eha
scenario = eha.Scenario(duration=0.05)
for method in eha.scenario.METHODS:
    print(repr(eha.sse(dataclasses.replace(scenario, solver=eha.SolverSettings(method=method)), "csmc",
                       {gains!r})))
""".format(gains=CSMC_OPTIMUM)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    scenario = eha.Scenario(duration=0.05)
    compiled = [eha.sse(dataclasses.replace(scenario, solver=eha.SolverSettings(method=method)), "csmc", CSMC_OPTIMUM)
                for method in eha.scenario.METHODS]
    assert [float(line) for line in proc.stdout.split()] == compiled
