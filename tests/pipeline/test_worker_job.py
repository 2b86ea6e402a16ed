"""A worker's job (:func:`pipeline.worker_job.execute_job`) is what Hydra's joblib launcher's
``execute_job`` makes of it: the task's config, Hydra's config, the working directory, the
logging, the .hydra record, the returned ``JobReturn``."""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

import pytest
from hydra._internal.callbacks import Callbacks
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.singleton import Singleton
from hydra.core.utils import JobStatus
from hydra.types import HydraContext
from hydra_plugins.hydra_joblib_launcher import _core
from omegaconf import OmegaConf

from pipeline import launch, worker_job
from pipeline.config import register_schemas
from test_composition import MIXES, _master_and_jobs, _sample

SWEEPS = [
    ["experiment=grid", "seed=0", "name=x"],
    ["experiment=table2", "seed=0,1", "hydra.verbose=true"],
    ["experiment=smoke", "+hydra.job.env_set.EHA_TEST_VALUE=set"],
    *[[a for a in args if a != "-m"] for args in MIXES if "-m" in args],
]


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def _task(cfg) -> dict:
    """What a job sees: its config, Hydra's, the folder it runs in, its environment and logging."""
    if cfg.get("seed") == 13:
        raise ValueError("a job that fails")
    root = logging.getLogger()
    return {
        "config": OmegaConf.to_yaml(cfg), "struct": OmegaConf.is_struct(cfg), "readonly": OmegaConf.is_readonly(cfg),
        "hydra": OmegaConf.to_yaml(HydraConfig.instance().cfg), "cwd": os.getcwd(),
        "env": os.environ.get("EHA_TEST_VALUE"), "level": root.level,
        "handlers": sorted((type(h).__name__, getattr(h, "baseFilename", "")) for h in root.handlers),
    }


def _launched(execute, context, master, idx, overrides) -> tuple[dict, dict[str, str]]:
    """The job's return as plain values, and the files of its .hydra record."""
    ret = execute(idx, list(overrides), context, master, _task, Singleton.get_state())
    assert HydraConfig.get().job.num == idx  # the job's Hydra config is left in place
    value = ret.return_value if ret.status == JobStatus.COMPLETED else repr(ret._return_value)
    record = Path(str(ret.hydra_cfg.hydra.runtime.output_dir)) / ".hydra"
    files = {p.name: p.read_text() for p in sorted(record.glob("*.yaml"))}
    shutil.rmtree(record.parent)
    return {"value": value, "status": ret.status, "cfg": OmegaConf.to_yaml(ret.cfg),
            "hydra_cfg": OmegaConf.to_yaml(ret.hydra_cfg), "overrides": ret.overrides,
            "working_dir": ret.working_dir, "task_name": ret.task_name}, files


@pytest.mark.parametrize("args", SWEEPS, ids=[" ".join(a) for a in SWEEPS])
def test_a_job_is_what_hydras_execute_job_makes_of_it(args, monkeypatch):
    register_schemas()
    monkeypatch.setenv("EHA_SWEEP_PID", "12345")
    monkeypatch.delenv("EHA_TEST_VALUE", raising=False)
    try:
        hydras, master, jobs = _master_and_jobs(args)
        context = HydraContext(config_loader=launch.SweepConfigLoader.of(hydras), callbacks=Callbacks(master))
        for idx, overrides in enumerate(_sample(jobs, 4)):
            theirs = _launched(_core.execute_job, context, master, idx, overrides)
            ours = _launched(worker_job.execute_job, context, master, idx, overrides)
            assert ours == theirs
            assert theirs[0]["status"] == JobStatus.COMPLETED and set(theirs[1]) == {
                "config.yaml", "hydra.yaml", "overrides.yaml"}
        assert ("EHA_TEST_VALUE=set" in " ".join(args)) == (theirs[0]["value"]["env"] == "set")
    finally:
        GlobalHydra.instance().clear()


def test_a_failed_job_returns_its_error_as_hydras_does():
    register_schemas()
    try:
        hydras, master, jobs = _master_and_jobs(["seed=13,14", "particles=2"])
        context = HydraContext(config_loader=launch.SweepConfigLoader.of(hydras), callbacks=Callbacks(master))
        theirs, ours = (_launched(execute, context, master, 0, jobs[0])
                        for execute in (_core.execute_job, worker_job.execute_job))
        assert ours == theirs and theirs[0]["status"] == JobStatus.FAILED
        assert "a job that fails" in ours[0]["value"]
    finally:
        GlobalHydra.instance().clear()


@pytest.mark.parametrize("override", ["hydra.job.chdir=true", "hydra.output_subdir=.hydra"])
def test_a_job_asking_for_more_runs_hydras_own_run_job(override, monkeypatch):
    register_schemas()
    lean = []
    monkeypatch.setattr(worker_job, "_run_job", lambda *args: lean.append(args))
    try:
        hydras, master, jobs = _master_and_jobs(["seed=0,1", "particles=2", override])
        context = HydraContext(config_loader=launch.SweepConfigLoader.of(hydras), callbacks=Callbacks(master))
        ret = worker_job.execute_job(0, list(jobs[0]), context, master, _task, Singleton.get_state())
        assert lean == [] and ret.status == JobStatus.COMPLETED
        assert ret.working_dir.endswith("s0") == override.startswith("hydra.job.chdir")
    finally:
        GlobalHydra.instance().clear()


def test_the_joblib_launcher_runs_the_pipelines_job_only_within_a_planned_sweep():
    from hydra.core.plugins import Plugins

    from pipeline import sweep

    Plugins.instance()  # its scan loads the plugin modules
    hydras = _core.execute_job
    assert hydras is not worker_job.execute_job
    with launch.planned_sweep(sweep.Plan("run", True, (), Path("."))):
        assert _core.execute_job is worker_job.execute_job
    assert _core.execute_job is hydras
