"""The assumption axes through the pipeline: evaluate with a digital controller against an
independent simulation, clear refusals of bad values, the config hash of paper-literal jobs,
common random numbers, the validation and bound-limited records, the robust objectives."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir

import eha
from pipeline.config import config_hash, register_schemas
from pipeline.objective import aggregate
from pipeline.sweep import CONF_DIR
from pipeline.validation import BOUND_MARGIN, bound_limited
from test_cli import run_cli

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "eha"))
from reference_solution import sampled_reference_sse  # noqa: E402

TINY = ["particles=2", "iterations=1", "duration=0.5", "validation.n_plants=3"]
#: config_hash of the default job of eha 0.4.0 (0.2.0's, before the assumption axes existed, was
#: 06791deb..., 0.3.0's ea302780...; the version is part of every hash): a later axis must leave
#: it as it is
DEFAULT_HASH = "5046b24f25462d9b18d057e34698c248cc924015f6b39d8fb7329130f1446641"


def _hash(overrides: list[str]) -> str:
    register_schemas()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return config_hash(compose("config", overrides=overrides))


def test_paper_literal_jobs_keep_their_hash():
    assert eha.__version__ == "0.4.0"  # a new version changes every hash on purpose
    assert _hash([]) == DEFAULT_HASH
    explicit = ["objective=nominal", "ensemble.n_plants=3", "controller.load_estimate_factor=1.0",
                "load.kind=constant", "load.step=100", "validation.n_plants=5", "cvar_level=0.5"]
    assert _hash(explicit) == DEFAULT_HASH
    assert len({_hash(["objective=mean"]), _hash(["objective=cvar"]), _hash(["objective=cvar", "cvar_level=0.5"]),
                _hash(["controller.sample_time=0.001"]), _hash(["load.kind=step"]), DEFAULT_HASH}) == 6


@pytest.mark.parametrize("controller, gains", [("msmc", "[300,3000,200,100]"), ("csmc", "[300000,1000,100,300]")])
def test_evaluate_digital_control_matches_an_independent_simulation(tmp_path, controller, gains):
    out = run_cli(["evaluate", f"controller={controller}", f"gains={gains}", "controller.sample_time=0.001",
                   "disturbance=5000", f"hydra.run.dir={tmp_path / 'ev'}"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    metrics = json.loads(out.stdout.strip().splitlines()[-1])
    ctrl = eha.CONTROLLERS[controller](sample_time=1e-3)
    reference = sampled_reference_sse(eha.Scenario(disturbance=5000.0), ctrl, json.loads(gains))
    assert metrics["sse"] == pytest.approx(reference, rel=1e-3)


@pytest.mark.parametrize("override, words", [
    ("controller.sample_time=0", ["controller.sample_time", "> 0 or null"]),
    ("controller.sample_time=9", ["controller.sample_time must be <= duration"]),
    ("controller.load_estimate_factor=nan", ["controller.load_estimate_factor", "finite"]),
    ("ensemble.n_plants=0", ["ensemble.n_plants must be an integer >= 1"]),
    ("validation.n_plants=0", ["validation.n_plants must be an integer >= 1"]),
    ("objective=median", ["objective must be one of", "'nominal', 'mean', 'worst', 'cvar'", "'median'"]),
    ("cvar_level=1.0", ["cvar_level must be in (0, 1)"]),
    ("load.kind=ramp", ["load.kind must be one of", "'constant', 'step', 'sine'"]),
    ("ensemble.spread.rho=0.1", ["ensemble.spread.rho is not a config key", "'kv', 'm'"]),
])
@pytest.mark.parametrize("command", ["run", "evaluate"])
def test_bad_assumption_values_are_refused_up_front(tmp_path, command, override, words):
    args = [command, override, f"hydra.run.dir={tmp_path / 'job'}"] + (["gains=[1,2,3,4]"] if command == "evaluate" else [])
    out = run_cli(args, cwd=tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    for word in words:
        assert word in out.stderr, out.stderr
    assert not (tmp_path / "job").exists() and not (tmp_path / "outputs").exists()


def test_robust_jobs_share_their_plants_and_record_validation(tmp_path):
    out = run_cli(["run", "-m", "algo=pso,gsa", "seed=0,1", "objective=cvar", "ensemble.n_plants=3",
                   "controller=msmc_fair", *TINY, "name=crn"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    results = [json.loads(p.read_text()) for p in sorted((tmp_path / "outputs" / "crn").glob("*/result.json"))]
    assert len(results) == 4
    assert len({r["ensemble_digest"] for r in results}) == 1  # common random numbers
    assert len({r["validation"]["digest"] for r in results}) == 1
    assert results[0]["ensemble_digest"] != results[0]["validation"]["digest"]  # held out
    for r in results:
        assert r["objective"] == {"kind": "cvar", "level": 0.9, "n_plants": 3}
        v = r["validation"]
        assert v["n_plants"] == 3 and 0.0 <= v["unstable_fraction"] <= 1.0
        assert {"median_sse", "p90_sse", "worst_sse", "chattering"} <= set(v)
        assert r["bound_limited"] == bound_limited(r["best_gains"], r["bounds"])
        assert r["nominal_sse"] == pytest.approx(r["metrics"]["sse"], rel=1e-12)
        assert r["config"]["controller"]["sample_time"] == 0.001


def test_skipped_job_gets_its_validation_and_keeps_its_tuning(tmp_path):
    args = ["run", *TINY, "name=old", "seed=3"]
    assert run_cli(args, cwd=tmp_path).returncode == 0
    path = next((tmp_path / "outputs" / "old").glob("*/result.json"))
    first = json.loads(path.read_text())
    old = {k: v for k, v in first.items() if k not in ("validation", "bound_limited", "nominal_sse", "objective")}
    path.write_text(json.dumps(old))  # as 0.2.0 wrote it
    out = run_cli(args, cwd=tmp_path)
    assert out.returncode == 0 and "1 skipped as up to date" in out.stdout
    again = json.loads(path.read_text())
    assert again["best_sse"] == first["best_sse"] and again["history"] == first["history"]
    assert again["validation"] == first["validation"] and again["bound_limited"] == first["bound_limited"]
    assert again["nominal_sse"] == first["best_sse"]


def test_bound_limited_names_the_gains_near_a_bound():
    bounds = {"c1": [0.0, 1000.0], "c2": [0.0, 1e4], "Q": [1.0, 2000.0], "K": [1.0, 2000.0]}
    edge = BOUND_MARGIN * 1000.0
    gains = {"c1": 1000.0 - 0.5 * edge, "c2": 5000.0, "Q": 1.0, "K": 1.0 + 2.0 * BOUND_MARGIN * 1999.0}
    assert bound_limited(gains, bounds) == ["c1", "Q"]


def test_robust_objectives_on_a_hand_made_ensemble():
    costs = np.array([[1.0, 2.0, 3.0, 10.0], [1.0, np.inf, 1.0, 1.0]])
    np.testing.assert_array_equal(aggregate(costs, "mean"), [4.0, np.inf])
    np.testing.assert_array_equal(aggregate(costs, "worst"), [10.0, np.inf])
    # cvar at 0.5: the mean of the worst ceil(0.5 * 4) = 2 plants; at 0.9 the worst one
    np.testing.assert_array_equal(aggregate(costs, "cvar", 0.5), [6.5, np.inf])
    np.testing.assert_array_equal(aggregate(costs, "cvar", 0.9), [10.0, np.inf])
    with pytest.raises(ValueError, match="objective must be one of"):
        aggregate(costs, "nominal")


def test_saved_trajectory_holds_the_input_between_controller_samples(tmp_path):
    out = run_cli(["run", *TINY, "controller.sample_time=0.005", "name=zoh"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    traj = pd.read_parquet(next((tmp_path / "outputs" / "zoh").glob("*/trajectory.parquet")))
    u = traj["u"].to_numpy()
    assert len(u) == 500
    np.testing.assert_array_equal(u, np.repeat(u[::5], 5))  # 5 ms holds on the 1 ms grid
    assert np.count_nonzero(np.diff(u[::5])) > 10
