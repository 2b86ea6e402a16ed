"""pipeline.validation: a sweep's store of validations gives the numbers the simulations give,
keyed by everything they depend on."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hydra.core.global_hydra import GlobalHydra

from pipeline import sweep, validation
from pipeline.config import build_controller, build_scenario, register_schemas

from test_cli import run_cli

SMALL = ["duration=0.5", "validation.n_plants=3"]


def _setup(*overrides: str):
    register_schemas()
    try:
        cfg = sweep._compose("config", [*SMALL, *overrides])
    finally:
        GlobalHydra.instance().clear()
    return cfg, build_scenario(cfg), build_controller(cfg)


GAINS = np.array([300.0, 2000.0, 5e4, 100.0])


class _CountScores:
    def __init__(self, monkeypatch):
        self.calls = 0
        score = validation.score

        def counting(*args):
            self.calls += 1
            return score(*args)

        monkeypatch.setattr(validation, "score", counting)


def test_a_stored_validation_is_read_and_equals_the_computed_one(tmp_path, monkeypatch):
    cfg, scenario, controller = _setup("validation.stress=[{label: slow, sample_time: 0.002}]")
    computed = validation.validate_gains(cfg, scenario, controller, GAINS)
    scores = _CountScores(monkeypatch)
    store = tmp_path / validation.STORE
    first = validation.validate_gains(cfg, scenario, controller, GAINS, store)
    assert scores.calls == 2  # the validation and its stress condition, computed
    assert first == computed and len(list(store.glob("*.json"))) == 1
    again = validation.validate_gains(cfg, scenario, controller, GAINS, store)
    assert scores.calls == 2  # read
    assert again == computed  # every float exactly (result.json sorts the keys either way)


@pytest.mark.parametrize("change", ["gains", "validation.seed=3", "controller=csmc", "plant.kv=0.018",
                                    "disturbance=5000", "solver.method=rodas"])
def test_a_validation_of_anything_else_is_computed(tmp_path, monkeypatch, change):
    cfg, scenario, controller = _setup()
    store = tmp_path / validation.STORE
    validation.validate_gains(cfg, scenario, controller, GAINS, store)
    scores = _CountScores(monkeypatch)
    gains = GAINS
    if change == "gains":
        gains = GAINS.copy()
        gains[2] = np.nextafter(gains[2], np.inf)  # one ulp
    else:
        cfg, scenario, controller = _setup(change)
    validation.validate_gains(cfg, scenario, controller, gains, store)
    assert scores.calls == 1
    assert len(list(store.glob("*.json"))) == 2


def test_an_unreadable_store_entry_is_computed_again(tmp_path, monkeypatch):
    cfg, scenario, controller = _setup()
    store = tmp_path / validation.STORE
    computed = validation.validate_gains(cfg, scenario, controller, GAINS, store)
    (entry,) = store.glob("*.json")
    entry.write_text('{"validation": {"median_sse"')  # cut short
    scores = _CountScores(monkeypatch)
    assert validation.validate_gains(cfg, scenario, controller, GAINS, store) == computed
    assert scores.calls == 1
    assert json.loads(entry.read_text())["validation"] == computed[0]  # written whole again


def test_a_store_that_cannot_be_written_only_costs_the_simulations(tmp_path):
    cfg, scenario, controller = _setup()
    blocked = tmp_path / "file"
    blocked.write_text("")
    computed = validation.validate_gains(cfg, scenario, controller, GAINS)
    assert validation.validate_gains(cfg, scenario, controller, GAINS, blocked / validation.STORE) == computed


def test_jobs_of_a_sweep_with_the_same_best_gains_score_them_once(tmp_path):
    """GSA's best of its first population is kept by both budgets at this seed: two jobs, the
    same best gains, one stored validation that one job computed and the other read (one
    worker: two jobs that run at once both compute it, as nothing waits for a validation)."""
    proc = run_cli(["run", "-m", "algo=gsa", "particles=3", "iterations=1,3", "seed=2", *SMALL, "name=v",
                    "hydra.launcher.n_jobs=1"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    root = tmp_path / "outputs/v"
    results = [json.loads(p.read_text()) for p in sorted(root.glob("*/result.json"))]
    assert len(results) == 2 and results[0]["best_gains"] == results[1]["best_gains"]
    assert results[0]["validation"] == results[1]["validation"]
    assert len(list((root / validation.STORE).glob("*.json"))) == 1
    read = ["validation read from the sweep's store" in p.read_text() for p in sorted(root.glob("*/job.log"))]
    assert sorted(read) == [False, True]


def test_a_killed_write_to_the_store_is_cleaned_before_a_launch(tmp_path, monkeypatch):
    from pipeline.launch import clean_stale

    monkeypatch.chdir(tmp_path)
    planned = sweep.plan("run", ["-m", "algo=pso,gsa", *SMALL, "name=s"])
    store = planned.jobs[0].job_dir.parent / validation.STORE
    store.mkdir(parents=True)
    (store / "kept.json").write_text("{}")
    (store / ".kept.json.x1y2.tmp").write_text('{"valid')  # what a kill mid-write leaves
    clean_stale(planned, up_to_date_only=True)
    assert sorted(p.name for p in store.iterdir()) == ["kept.json"]


def test_force_recomputes_the_validations_too(tmp_path, monkeypatch):
    cfg, scenario, controller = _setup()
    store = tmp_path / validation.STORE
    computed = validation.validate_gains(cfg, scenario, controller, GAINS, store)
    scores = _CountScores(monkeypatch)
    assert validation.validate_gains(cfg, scenario, controller, GAINS, store, reuse=False) == computed
    assert scores.calls == 1
