"""A job in a worker of Hydra's joblib launcher, its config copied once instead of five times.

Hydra's ``execute_job`` and ``run_job`` build a job's view of its config in three calls of
``HydraConfig.set_config`` (each a masked copy of the whole config, about 15 ms) and two deep
copies (the job's config less its hydra node, and the Hydra config for the job's return, 27
ms), about a third of a worker's time between two of the grid's jobs. :func:`execute_job`
takes the same steps with one ``set_config`` that shares the config's hydra node instead of
copying it (the job's output folder is written into that node, instead of making the Hydra
config again), and the task's config copied from the one its composition made
(:func:`offer_task_config`; a masked copy of the job's keys otherwise): the same config,
Hydra config, working directory, logging, callbacks, and the same
:class:`~hydra.core.utils.JobReturn`. A job whose Hydra config asks for more than the
pipeline's configs use (Hydra writing ``.hydra/`` itself, a working directory change) runs
Hydra's own ``run_job``.

Hydra's ``launch`` hands every job the same context, config, task function and singleton
state, which joblib pickles anew for each job (96 kB, about 21 ms in the launching process,
on the cores the workers need) and each worker unpickles; and each job's return carries its
configs back (48 kB, 10 ms to pickle in the worker). :class:`LaunchArguments` pickles those
arguments once per launch, and :func:`execute_launched_job` returns the job's outcome without
its configs (they stay in the job's ``.hydra`` record). Used within
:func:`pipeline.launch.planned_sweep` only.
"""

from __future__ import annotations

import os
import pickle
import threading
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.singleton import Singleton
from hydra.core.utils import (JobReturn, JobRuntime, JobStatus, _flush_loggers, configure_log, env_override,
                              run_job, setup_globals)
from hydra.types import HydraContext, TaskFunction
from joblib.externals import cloudpickle
from omegaconf import DictConfig, OmegaConf, flag_override, open_dict, read_write

from . import callbacks as job_records

JOB_DIR_KEY, JOB_SUBDIR_KEY = "hydra.sweep.dir", "hydra.sweep.subdir"


def execute_job(idx: int, overrides: Sequence[str], hydra_context: HydraContext, config: DictConfig,
                task_function: TaskFunction, singleton_state: dict[Any, Any]) -> JobReturn:
    """``hydra_plugins.hydra_joblib_launcher._core.execute_job``, the same arguments and return."""
    setup_globals()
    Singleton.set_state(singleton_state)
    sweep_config = hydra_context.config_loader.load_sweep_config(config, list(overrides))
    with open_dict(sweep_config):
        sweep_config.hydra.job.id = f"{sweep_config.hydra.job.name}_{idx}"
        sweep_config.hydra.job.num = idx
    if not _lean_path_applies(sweep_config):
        HydraConfig.instance().set_config(sweep_config)
        return run_job(hydra_context=hydra_context, config=sweep_config, task_function=task_function,
                       job_dir_key=JOB_DIR_KEY, job_subdir_key=JOB_SUBDIR_KEY)
    return _run_job(hydra_context, sweep_config, task_function)


#: The singletons a worker keeps for all the jobs of a launch, as it keeps the config loader:
#: Hydra's config store and its global Hydra, which a job only reads (5 ms a job to unpickle).
KEPT_SINGLETONS = (ConfigStore, GlobalHydra)


class LaunchArguments:
    """The arguments Hydra's joblib ``launch`` passes every job alike, pickled once.

    Pickling one of these copies two byte strings made on the first pickling (with
    cloudpickle, as joblib's: the task function may live in ``__main__``). A worker unpickles
    once per launch what no job changes: the config (Hydra's loader only reads it), the task
    function, the context's config loader (:class:`pipeline.launch.SweepConfigLoader` keeps
    its compositions in the worker anyway) and the :data:`KEPT_SINGLETONS`. It unpickles afresh
    for every job, as each job of Hydra's own launch gets them, the context's callbacks
    (which may keep state) and the other singletons (a job's Hydra config is set into them).
    """

    def __init__(self, hydra_context: HydraContext, config: DictConfig, task_function: TaskFunction,
                 singleton_state: dict[Any, Any]) -> None:
        self.hydra_context, self.config = hydra_context, config
        self.task_function, self.singleton_state = task_function, singleton_state
        self._key = uuid.uuid4().hex
        self._pickled: tuple[bytes, bytes] | None = None
        self._lock = threading.Lock()  # joblib may pickle from more than one thread

    def same_as(self, hydra_context: HydraContext, config: DictConfig, task_function: TaskFunction,
                singleton_state: dict[Any, Any]) -> bool:
        return (self.hydra_context is hydra_context and self.config is config
                and self.task_function is task_function and self.singleton_state is singleton_state)

    def __reduce__(self) -> tuple[Any, ...]:
        with self._lock:
            if self._pickled is None:
                instances = self.singleton_state["instances"]
                kept = {cls: instances[cls] for cls in KEPT_SINGLETONS if cls in instances}
                fresh = {**self.singleton_state,
                         "instances": {cls: obj for cls, obj in instances.items() if cls not in kept}}
                self._pickled = (
                    cloudpickle.dumps((self.config, self.task_function, self.hydra_context.config_loader, kept)),
                    cloudpickle.dumps((self.hydra_context.callbacks, fresh)))
        return _received_arguments, (self._key, *self._pickled)


#: In a worker: what it keeps of the launch it last ran a job of (:class:`LaunchArguments`).
_received: dict[str, tuple[DictConfig, TaskFunction, Any, dict[type, Any]]] = {}


def _received_arguments(key: str, kept: bytes, fresh: bytes) -> LaunchArguments:
    if key not in _received:
        _received.clear()
        _received[key] = pickle.loads(kept)
    config, task_function, config_loader, kept_instances = _received[key]
    callbacks, singleton_state = pickle.loads(fresh)
    singleton_state["instances"].update(kept_instances)
    return LaunchArguments(HydraContext(config_loader=config_loader, callbacks=callbacks), config, task_function,
                           singleton_state)


def execute_launched_job(idx: int, overrides: Sequence[str], arguments: LaunchArguments) -> JobReturn:
    """:func:`execute_job` with the launch's :class:`LaunchArguments`; the job's return
    without the configs (Hydra's sweepers read its status and return value only)."""
    ret = execute_job(idx, overrides, arguments.hydra_context, arguments.config, arguments.task_function,
                      arguments.singleton_state)
    return JobReturn(overrides=ret.overrides, working_dir=ret.working_dir, task_name=ret.task_name,
                     status=ret.status, _return_value=ret._return_value)


def _lean_path_applies(config: DictConfig) -> bool:
    """Whether :func:`_run_job` does all that Hydra's ``run_job`` would for this config."""
    job = config.hydra.job
    return config.hydra.output_subdir is None and job.chdir is not None and not job.chdir


def _run_job(hydra_context: HydraContext, config: DictConfig, task_function: TaskFunction) -> JobReturn:
    # hydra.core.utils.run_job (Hydra 1.3), for a job that keeps its working directory and
    # whose .hydra/ Hydra does not write
    callbacks = hydra_context.callbacks
    # the job's Hydra config stays in place after the job, as the one execute_job sets does
    # after Hydra's run_job
    hydra_config = _set_hydra_config(config)  # the folder's keys may interpolate through it
    output_dir = os.path.join(str(OmegaConf.select(config, JOB_DIR_KEY)), str(OmegaConf.select(config, JOB_SUBDIR_KEY)))
    # into the config, whose hydra node the Hydra config shares: what Hydra's second
    # set_config would give, without copying the whole config again
    runtime = config.hydra.runtime
    with read_write(runtime), open_dict(runtime):
        runtime.output_dir = os.path.abspath(output_dir)
    ret = JobReturn()
    task_cfg = task_config(config)
    ret.cfg = task_cfg
    job_records.offer_record(config, task=task_cfg)  # its config.yaml is of the task config
    # the Hydra config itself, not a copy: nothing changes it once the job has it (the
    # next job's set_config makes a new one)
    ret.hydra_cfg = hydra_config.cfg
    overrides = OmegaConf.to_container(config.hydra.overrides.task)
    assert isinstance(overrides, list)
    ret.overrides = overrides
    Path(output_dir).mkdir(parents=True, exist_ok=True)
    ret.working_dir = os.getcwd()
    configure_log(config.hydra.job_logging, config.hydra.verbose)
    with env_override(ret.hydra_cfg.hydra.job.env_set):
        callbacks.on_job_start(config=config, task_function=task_function)
        try:
            ret.return_value = task_function(task_cfg)
            ret.status = JobStatus.COMPLETED
        except Exception as e:  # noqa: BLE001 - Hydra's run_job keeps the job's error in its return
            ret.return_value = e
            ret.status = JobStatus.FAILED
    ret.task_name = JobRuntime.instance().get("name")
    _flush_loggers()
    callbacks.on_job_end(config=config, job_return=ret)
    return ret


def _set_hydra_config(config: DictConfig) -> HydraConfig:
    """``HydraConfig.instance().set_config(config)``, with the config's own hydra node in
    place of the copy Hydra makes of it (6 ms a job): the same node, read-only, its parent the
    job's config, in a config of its own; returns the ``HydraConfig``."""
    hydra_config = HydraConfig.instance()
    OmegaConf.set_readonly(config.hydra, True)
    view = OmegaConf.create()
    with flag_override(view, "no_deepcopy_set_nodes", True):  # as Hydra's own composition sets nodes
        view.hydra = config.hydra
    config.hydra._set_parent(config)  # interpolations from the hydra node reach the job's keys
    hydra_config.cfg = view
    return hydra_config


#: The job config whose task config its loader offered to make (:func:`offer_task_config`),
#: and the maker.
_offered: tuple[DictConfig, Callable[[], DictConfig]] | None = None


def offer_task_config(config: DictConfig, make: Callable[[], DictConfig]) -> None:
    """Say that ``make()`` gives :func:`task_config` of ``config`` for less than copying it:
    used once, by the next job whose config is ``config`` itself, and only while nothing
    outside the hydra node changes ``config``."""
    global _offered
    _offered = (config, make)


def task_config(config: DictConfig) -> DictConfig:
    """The job's config less its hydra node, as Hydra's deep copy and deletion give it (its
    keys in order, its struct and read-only flags): what its loader offered for it, or a
    masked copy of the other keys."""
    global _offered
    offered, _offered = _offered, None
    task_cfg = offered[1]() if offered is not None and offered[0] is config else masked_task_config(config)
    OmegaConf.set_struct(task_cfg, OmegaConf.is_struct(config))
    OmegaConf.set_readonly(task_cfg, OmegaConf.is_readonly(config))
    return task_cfg


def masked_task_config(config: DictConfig) -> DictConfig:
    """A masked copy of the config's keys other than ``hydra`` (without its flags)."""
    return OmegaConf.masked_copy(config, [key for key in config.keys() if key != "hydra"])
