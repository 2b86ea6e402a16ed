"""Public API contracts: shapes, names, results objects and argument validation."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import eha

GAINS = [500.0, 5000.0, 5e4, 500.0]


def test_default_scenario_is_the_papers():
    s = eha.Scenario()
    assert (s.disturbance, s.duration, s.sample_time, s.n_samples) == (10500.0, 8.0, 0.001, 8000)
    assert s.plant.u_max == 10.0
    assert isinstance(s.reference, eha.ShapedSquareWave)
    assert (s.reference.amplitude, s.reference.period, s.reference.omega) == (1.0, 4.0, 20.0)


def test_sse_is_a_float_for_one_gain_set_and_an_array_for_a_batch():
    s = eha.Scenario(duration=2.0)
    one = eha.sse(s, "msmc", GAINS)
    batch = eha.sse(s, "msmc", np.array([GAINS, GAINS]))
    assert isinstance(one, float)
    assert batch.shape == (2,)
    assert batch[0] == batch[1] == one


def test_trajectory_has_named_arrays_and_to_pandas():
    s = eha.Scenario(duration=2.0)
    traj = eha.simulate(s, "csmc", [5e4, 500.0, 5e5, 500.0])
    df = traj.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == list(eha.Trajectory.COLUMNS)
    assert len(df) == 2000
    np.testing.assert_array_equal(traj.t, np.arange(2000) * 1e-3)
    np.testing.assert_array_equal(traj.e, traj.x1 - traj.r)
    assert traj.sse == pytest.approx(float(np.sum(traj.e**2)), rel=1e-12)
    assert traj.sse == eha.sse(s, "csmc", [5e4, 500.0, 5e5, 500.0])


def test_controller_objects_carry_bounds_names_and_switches():
    msmc, csmc = eha.make_controller("msmc"), eha.make_controller("CSMC")
    assert msmc.gain_names == csmc.gain_names == ("c1", "c2", "Q", "K")
    np.testing.assert_array_equal(msmc.bounds_array(), [[0, 1e3], [0, 1e4], [0, 1e5], [0, 1e3]])
    np.testing.assert_array_equal(csmc.bounds_array(), [[0, 1e5], [0, 1e3], [0, 1e6], [0, 1e3]])
    assert msmc.disturbance_feedforward and not csmc.disturbance_feedforward
    # without the feedforward the MSMC no longer cancels the load exactly: a different run
    s = eha.Scenario(duration=2.0)
    assert eha.sse(s, eha.MSMC(disturbance_feedforward=False), GAINS) != eha.sse(s, "msmc", GAINS)


def test_metrics_are_all_present_and_consistent():
    traj = eha.simulate(eha.Scenario(), "msmc", GAINS)
    metrics = eha.compute_metrics(traj, 10.0)
    assert set(metrics) == set(eha.METRIC_NAMES)
    assert metrics["sse"] == pytest.approx(traj.sse, rel=1e-12)
    assert metrics["ise"] == pytest.approx(metrics["sse"] * 1e-3, rel=1e-2)
    assert metrics["max_abs_error"] == np.abs(traj.e).max()
    assert 0.0 <= metrics["saturated_fraction"] <= 1.0
    assert metrics["chattering"] > 0 and metrics["control_energy"] > 0


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda: eha.sse(eha.Scenario(), "msmc", [1.0, 2.0, 3.0]), ["gains", "shape", "(4,)"]),
        (lambda: eha.sse(eha.Scenario(), "msmc", [1.0, np.nan, 3.0, 4.0]), ["gains", "finite", "c2"]),
        (lambda: eha.sse(eha.Scenario(), "pid", GAINS), ["controller", "csmc", "msmc"]),
        (lambda: eha.Scenario(duration=-1.0), ["duration", "> 0"]),
        (lambda: eha.Scenario(sample_time=0.003), ["duration/sample_time", "whole number"]),
        (lambda: eha.Scenario(disturbance=float("nan")), ["disturbance"]),
        (lambda: eha.PlantParams(m=0.0), ["plant.m", "> 0"]),
        (lambda: eha.PlantParams(u_max=-1.0), ["plant.u_max"]),
        (lambda: eha.MSMC(bounds={"c1": (5, 1), "c2": (0, 1), "Q": (0, 1), "K": (0, 1)}),
         ["controller.bounds.c1", "below"]),
        (lambda: eha.MSMC(bounds={"c1": (0, 1)}), ["controller.bounds", "c2"]),
        (lambda: eha.ShapedSquareWave(period=0.0), ["reference.period"]),
        (lambda: eha.simulate(eha.Scenario(), "msmc", [GAINS, GAINS]), ["simulate", "(4,)"]),
    ],
)
def test_bad_arguments_raise_a_value_error_naming_them(call, words):
    with pytest.raises(ValueError) as info:
        call()
    for word in words:
        assert word in str(info.value)


def test_a_new_process_reuses_the_compiled_kernels():
    code = (
        "import eha; from eha.simulator import _sse_batch_expm as c, _sse_batch_sampled as s; "
        "eha.sse(eha.Scenario(duration=0.1), 'msmc', [1.0, 1.0, 1.0, 1.0]); "
        "eha.sse(eha.Scenario(duration=0.1), eha.MSMC(sample_time=1e-3), [1.0, 1.0, 1.0, 1.0]); "
        "print(sum(sum(k.stats.cache_hits.values()) for k in (c, s)), "
        "sum(sum(k.stats.cache_misses.values()) for k in (c, s)))"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # fills the cache
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    hits, misses = map(int, out.stdout.split())
    assert hits >= 2 and misses == 0


@pytest.mark.parametrize("controller", [eha.MSMC(), eha.CSMC(phi=0.5, load_estimate_factor=0.5, sample_time=0.002)])
def test_a_controller_pickles_and_comes_back_equal(controller):
    import pickle

    back = pickle.loads(pickle.dumps(controller, protocol=pickle.HIGHEST_PROTOCOL))
    assert back == controller and type(back) is type(controller)
    assert (back.name, back.code) == (controller.name, controller.code)
    assert dict(back.bounds) == dict(controller.bounds)
    with pytest.raises(TypeError):
        back.bounds["c1"] = (0.0, 1.0)  # still read-only
