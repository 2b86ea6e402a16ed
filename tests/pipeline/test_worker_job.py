"""A worker's job (:func:`pipeline.worker_job.execute_job`) is what Hydra's joblib launcher's
``execute_job`` makes of it: the task's config, Hydra's config, the working directory, the
logging, the .hydra record, the returned ``JobReturn``."""

from __future__ import annotations

import logging
import os
import pickle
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


def test_the_launch_arguments_are_pickled_once_and_a_worker_keeps_what_no_job_changes(monkeypatch):
    register_schemas()
    try:
        hydras, master, jobs = _master_and_jobs(["seed=0,1", "particles=2"])
        context = HydraContext(config_loader=launch.SweepConfigLoader.of(hydras), callbacks=Callbacks(master))
        arguments = worker_job.LaunchArguments(context, master, _task, Singleton.get_state())
        dumps = []
        real = worker_job.cloudpickle.dumps
        monkeypatch.setattr(worker_job.cloudpickle, "dumps", lambda obj: dumps.append(obj) or real(obj))
        first, second = (pickle.loads(pickle.dumps(arguments)) for _ in range(2))
        assert len(dumps) == 2  # the kept part and the fresh part, once each
        assert first.config is second.config and first.task_function is second.task_function
        assert first.hydra_context.config_loader is second.hydra_context.config_loader
        assert first.hydra_context.callbacks is not second.hydra_context.callbacks
        assert first.singleton_state is not second.singleton_state
        assert set(first.singleton_state["instances"]) == set(Singleton.get_state()["instances"])
        for cls, instance in first.singleton_state["instances"].items():
            assert (instance is second.singleton_state["instances"][cls]) == (cls in worker_job.KEPT_SINGLETONS)
        assert OmegaConf.to_yaml(first.config) == OmegaConf.to_yaml(master)
        # another launch's arguments: its own config
        other = pickle.loads(pickle.dumps(worker_job.LaunchArguments(context, master, _task, Singleton.get_state())))
        assert other.config is not first.config
    finally:
        GlobalHydra.instance().clear()


def test_a_launched_job_returns_hydras_outcome_without_the_configs(monkeypatch):
    register_schemas()
    monkeypatch.setenv("EHA_SWEEP_PID", "12345")
    try:
        hydras, master, jobs = _master_and_jobs(["seed=0,13", "particles=2"])
        context = HydraContext(config_loader=launch.SweepConfigLoader.of(hydras), callbacks=Callbacks(master))
        for idx, overrides in enumerate(jobs):
            theirs, _ = _launched(_core.execute_job, context, master, idx, overrides)
            arguments = pickle.loads(pickle.dumps(worker_job.LaunchArguments(context, master, _task,
                                                                             Singleton.get_state())))
            ret = pickle.loads(pickle.dumps(worker_job.execute_launched_job(idx, list(overrides), arguments)))
            value = ret.return_value if ret.status == JobStatus.COMPLETED else repr(ret._return_value)
            assert (value, ret.status, ret.overrides, ret.working_dir, ret.task_name) == (
                theirs["value"], theirs["status"], theirs["overrides"], theirs["working_dir"], theirs["task_name"])
            assert ret.cfg is None and ret.hydra_cfg is None
    finally:
        GlobalHydra.instance().clear()


def test_within_a_planned_sweep_the_launch_hands_each_job_the_same_launch_arguments():
    from hydra.core.plugins import Plugins

    from pipeline import sweep

    Plugins.instance()
    hydras_delayed = _core.delayed
    shared = ("context", "config", _task, {"instances": {}})
    with launch.planned_sweep(sweep.Plan("run", True, (), Path("."))):
        calls = [_core.delayed(_core.execute_job)(idx, [f"seed={idx}"], *shared) for idx in range(3)]
        other = _core.delayed(len)("abc")
    assert _core.delayed is hydras_delayed
    assert {function for function, _, _ in calls} == {worker_job.execute_launched_job}
    assert [args[:2] for _, args, _ in calls] == [(idx, [f"seed={idx}"]) for idx in range(3)]
    (arguments,) = {id(args[2]): args[2] for _, args, _ in calls}.values()
    assert (arguments.hydra_context, arguments.config, arguments.task_function) == shared[:3]
    assert other[0] is len  # any other call as joblib's delayed makes it
