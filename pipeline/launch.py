"""Starting a sweep: the kernels compiled once, and Hydra's basic sweeper told what the
pipeline's planner already knows.

:func:`start_workers` starts the joblib launcher's workers while the sweep is planned, and
:func:`compile_kernels` compiles (or loads) the simulator's kernels once, in one of those
workers (or else in the launching process) before any job, so that the workers load numba's
cache instead of all compiling the same kernels at once on a fresh install.
:func:`clean_stale` removes what killed writes left in the jobs' folders that no job of the
launch will clean up.

Before a sweep starts, :func:`pipeline.sweep.plan` has composed and validated every job and
found which are up to date. Hydra's basic sweeper would then compose every job once more, one
after the other in the launching process, before the first one starts
(``validate_batch_is_legal``: about 0.17 s a job, 26 s of idle workers for the paper's
150-job grid), and hand the up-to-date jobs to the workers too, each of which composes its
config again only to find its result there. :func:`planned_sweep` skips both for the duration of
a launch: the batch holds the plan's pending jobs only, and is not composed again in this
process. A batch entry the plan does not know is launched as before (the job itself checks
whether it is up to date). Within the same block each joblib worker composes a set of group
choices once (:class:`SweepConfigLoader`) instead of composing every job whole, and runs each
job with :func:`pipeline.worker_job.execute_job` (the config copied once, not five times).
"""

from __future__ import annotations

import contextlib
import copy
import importlib
import os
import pickle
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra._internal.config_loader_impl import ConfigLoaderImpl, get_overrides_dirname
from hydra._internal.config_repository import IConfigRepository
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.config_search_path import ConfigSearchPath
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.core.plugins import Plugins
from hydra.core.singleton import Singleton
from hydra.types import HydraContext, RunMode
from omegaconf import DictConfig, OmegaConf, open_dict

from . import callbacks, worker_job
from .sweep import Plan, _value_node, composition_file, composition_key, split_overrides

_BASIC_SWEEPER = f"{BasicSweeper.__module__}.{BasicSweeper.__name__}"
#: The launcher whose workers get a :class:`SweepConfigLoader` (Hydra's registry name).
JOBLIB_LAUNCHER = "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"


class _Copier:
    """Copies of a config: unpickled from the bytes it was pickled to once (2 ms for a job's
    config), or deep-copied (10 ms) where pickle cannot name a class the config refers to (a
    plugin's config class that Hydra's plugin scan imported again)."""

    def __init__(self, config: DictConfig) -> None:
        self.config = config
        try:
            self.pickled: bytes | None = pickle.dumps(config, protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, TypeError, AttributeError):
            self.pickled = None

    def copy(self) -> DictConfig:
        return copy.deepcopy(self.config) if self.pickled is None else pickle.loads(self.pickled)


class _Composition(_Copier):
    """A composed config, copied for each job that starts from it (:class:`_Copier`), and
    the task's part of it (:func:`pipeline.worker_job.masked_task_config`), made once and
    copied the same way for each job."""

    def __init__(self, config: DictConfig) -> None:
        super().__init__(config)
        self._task: _Copier | None = None

    @classmethod
    def unpickled(cls, pickled: bytes) -> _Composition:
        """The composition that was pickled to ``pickled`` (:attr:`pickled` of another)."""
        composition = cls.__new__(cls)
        composition.config, composition.pickled, composition._task = pickle.loads(pickled), pickled, None
        return composition

    def task_copy(self, config: DictConfig, values: Sequence[Override]) -> DictConfig:
        """:func:`pipeline.worker_job.masked_task_config` of ``config``, a copy of this
        composition to which the plain ``values`` were applied, without copying ``config``:
        the composition's, with each of those leaves set to the value ``config`` holds there
        (as its typed node converted it: ``disturbance=10500`` is 10500.0); a masked copy of
        ``config`` where a value is not on a leaf of both."""
        if self._task is None:
            self._task = _Copier(worker_job.masked_task_config(self.config))
        task = self._task.copy()
        for override in values:
            key = override.get_key_element()
            source, target = _value_node(config, key), _value_node(task, key)
            if source is None or target is None:
                return worker_job.masked_task_config(config)
            target._set_value(source._value())
        return task


@dataclass
class _WorkerCache:
    """What a worker process keeps for :class:`SweepConfigLoader`, for one launch at a time:
    the compositions of group choices, the config repositories (which groups exist), and
    the overrides parsed so far."""

    launch: str | None = None
    composed: dict[tuple[Any, ...], _Composition] = field(default_factory=dict)
    repositories: dict[tuple[Any, ...], IConfigRepository] = field(default_factory=dict)
    parsed: dict[str, Override] = field(default_factory=dict)

    def of_launch(self, launch: str) -> _WorkerCache:
        """The cache, emptied if it was another launch's (the config files may have changed)."""
        if self.launch != launch:
            self.launch = launch
            self.composed.clear()
            self.repositories.clear()
        return self


_CACHE = _WorkerCache()


class SweepConfigLoader(ConfigLoaderImpl):
    """Hydra's config loader, composing the group choices of a sweep's jobs once per process.

    :meth:`load_sweep_config` gives the config Hydra's own gives (the hydra node included:
    its overrides, ``hydra.job.override_dirname``, ``hydra.runtime``), but composes with Hydra
    only the overrides that are not plain values (group choices, additions, deletions, Hydra's
    own keys) and caches that composition in the worker process; a job's values are set on a
    copy, with Hydra's own code. The cache belongs to one launch (``launch``): a worker that a
    later launch reuses composes afresh, since the config files may have changed in between.
    Any error of this path falls back on Hydra's own composition, so that a bad override
    fails as it always has. Defined here, in an importable module, so that the workers can
    unpickle it.

    The workers of a launch on one machine also share their compositions through the folder
    ``shared``: a worker that needs a set of group choices the planner or another worker
    composed first unpickles that one (2 ms instead of 0.15-0.2 s). The planner has composed
    every set of the sweep's jobs in the same way (:func:`pipeline.sweep.composition_key`), so
    a worker composes only what the planner's key missed (a group that only ``hydra.searchpath``
    adds, a composition that pickle cannot name).

    Parameters
    ----------
    config_search_path
        Where Hydra looks for configs (the launching process's loader's).
    launch
        A name unique to the launch.
    shared
        A folder only this user can write in, for the launch alone (the launching process
        makes it and removes it after the launch), or None: no sharing.
    """

    def __init__(self, config_search_path: ConfigSearchPath, launch: str, shared: str | None = None) -> None:
        super().__init__(config_search_path=config_search_path)
        self.launch = launch
        self.shared = shared

    def __setstate__(self, state: dict[str, Any]) -> None:
        # unpickled in a worker, with the job it is to compose, before the job starts
        self.__dict__.update(state)
        _keep_plugins_across_jobs()

    @classmethod
    def of(cls, loader: Any, shared: str | None = None) -> Any:
        """A :class:`SweepConfigLoader` for a new launch in place of Hydra's ``loader``
        (``loader`` itself if it is not Hydra's own kind), sharing its compositions through
        ``shared``."""
        if type(loader) is not ConfigLoaderImpl and not isinstance(loader, cls):
            return loader
        return cls(loader.config_search_path, launch=uuid.uuid4().hex, shared=shared)

    def _shared_path(self, key: tuple[str, tuple[str, ...]]) -> Path | None:
        if self.shared is None:
            return None
        return Path(self.shared) / composition_file(self.config_search_path, key)

    def _composed(self, key: tuple[Any, ...]) -> _Composition:
        """The composition of ``key`` (config name, overrides composed): the one the planner or
        another worker of the launch shared, or one composed here (and shared)."""
        path = self._shared_path(key)
        if path is not None:
            with contextlib.suppress(Exception):  # none there yet, or not one this worker can use
                return _Composition.unpickled(path.read_bytes())
        composition = _Composition(self.load_configuration(config_name=key[0], overrides=list(key[1]),
                                                           run_mode=RunMode.RUN))
        if path is not None and composition.pickled is not None:
            # sharing is an optimisation: a folder that is gone or full leaves the job as it is
            with contextlib.suppress(OSError):
                partial = path.with_suffix(f".{os.getpid()}.tmp")
                partial.write_bytes(composition.pickled)
                os.replace(partial, path)
        return composition

    def load_sweep_config(self, master_config: DictConfig, sweep_overrides: list[str]) -> DictConfig:
        """The config of one job of the sweep, as :meth:`ConfigLoaderImpl.load_sweep_config`."""
        try:
            return self._load_from_cache(master_config, list(sweep_overrides))
        except Exception as exc:  # noqa: BLE001 - Hydra's own composition raises what it raises
            cfg = super().load_sweep_config(master_config, list(sweep_overrides))
            _fallback_warning(exc)  # this path failed where Hydra's did not: say so, once
            return cfg

    def _load_from_cache(self, master_config: DictConfig, sweep_overrides: list[str]) -> DictConfig:
        # the steps of ConfigLoaderImpl.load_sweep_config and _load_configuration_impl, with
        # the composition of the group choices cached
        cache = _CACHE.of_launch(self.launch)
        overrides = list(OmegaConf.to_container(master_config.hydra.overrides.hydra)) + sweep_overrides
        config_name = master_config.hydra.job.config_name
        for line in overrides:
            if line not in cache.parsed:
                (cache.parsed[line],) = OverridesParser.create().parse_overrides([line])
        parsed = [cache.parsed[line] for line in overrides]
        of_hydra = [o for o in parsed if o.is_hydra_override()]
        of_task = [o for o in parsed if not o.is_hydra_override()]
        # Hydra's repository of this composition knows which keys are groups (hydra.searchpath
        # may add some)
        where = (config_name, tuple(o.input_line for o in of_hydra))
        if where not in cache.repositories:
            cache.repositories[where] = self._parse_overrides_and_create_caching_repo(
                config_name, [o.input_line for o in of_hydra])[1]
        composed, values = split_overrides(parsed, is_group=cache.repositories[where].group_exists)
        key = composition_key(config_name, composed)
        if key not in cache.composed:
            cache.composed[key] = self._composed(key)
        composition = cache.composed[key]
        cfg = composition.copy()
        ConfigLoaderImpl._apply_overrides_to_config(values, cfg)
        # the task's config, if the job asks for it, from the composition's: what the lines
        # below change is all in the hydra node, which the task's config leaves out
        worker_job.offer_task_config(cfg, lambda: composition.task_copy(cfg, values))
        # ... and its record, the hydra keys its launch does not write from the composition's
        callbacks.offer_record(cfg, composition=(self.launch, key))
        # what Hydra's composition records of the overrides: all of them, in their order, after
        # what the config itself has there
        for name, own in (("hydra", of_hydra), ("task", of_task)):
            recorded = list(cfg.hydra.overrides[name])
            composed_here = sum(o.is_hydra_override() == (name == "hydra") for o in composed)
            cfg.hydra.overrides[name] = recorded[:len(recorded) - composed_here] + [o.input_line for o in own]
        dirname = cfg.hydra.job.config.override_dirname
        with open_dict(cfg.hydra):
            for name in cfg.hydra.job.env_copy:
                cfg.hydra.job.env_set[name] = os.environ[name]
        cfg.hydra.runtime.cwd = os.getcwd()
        cfg.hydra.job.override_dirname = get_overrides_dirname(
            overrides=of_task, kv_sep=dirname.kv_sep, item_sep=dirname.item_sep, exclude_keys=dirname.exclude_keys)
        OmegaConf.copy_cache(from_config=master_config, to_config=cfg)
        return cfg


_warned = False


def _fallback_warning(exc: Exception) -> None:
    """On stderr, once per process: the sweep's loader fell back on Hydra's composition for a
    job Hydra composes (the job is right, every job of the worker composed whole: slower)."""
    global _warned
    if not _warned:
        _warned = True
        print(f"warning: pipeline.launch.SweepConfigLoader fell back on Hydra's own composition "
              f"({type(exc).__name__}: {exc}); the jobs are the same, composed more slowly", file=sys.stderr,
              flush=True)


def _keep_plugins_across_jobs() -> None:
    """In this (worker) process, Hydra's ``Singleton.set_state`` keeps the process's plugin
    registry instead of scanning the installed plugins again.

    The joblib launcher restores Hydra's singletons at the start of every job; they travel
    without the plugin registry, which ``set_state`` then rebuilds by walking every
    ``hydra_plugins`` package on disk (20-40 ms a job). The plugins installed do not change
    while a worker lives, so the registry it built once is the one a new scan would build.
    """
    set_state = Singleton.__dict__["set_state"].__func__
    if getattr(set_state, "keeps_plugins", False):
        return

    def set_state_keeping_plugins(state: Any) -> None:
        plugins = Singleton._instances.get(Plugins)
        if plugins is not None and Plugins not in state["instances"]:
            state = {**state, "instances": {**state["instances"], Plugins: plugins}}
        set_state(state)

    set_state_keeping_plugins.keeps_plugins = True  # type: ignore[attr-defined]
    Singleton.set_state = staticmethod(set_state_keeping_plugins)


def _hydras_basic_sweeper() -> type[BasicSweeper]:
    # Hydra's plugin scan loads its plugin modules afresh: the class it instantiates is the
    # one in its registry, not necessarily the one imported above
    return Plugins.instance().class_name_to_class.get(_BASIC_SWEEPER, BasicSweeper)


def compile_kernels(plan: Plan) -> None:
    """Compile the kernels the plan's pending jobs run (continuous control by solver method,
    and/or sampled-data control), or load them from the cache; nothing when every job is up
    to date.

    With the workers :func:`start_workers` started, one of them does it while this process
    goes on starting the launch (its clean-up and Hydra's app, about 1.5 s), and the launch
    waits for it before its first job (:func:`wait_for_kernels`); without them, this process
    does it here. Either way the kernels are compiled once, before any job, and every worker
    loads them from numba's cache.
    """
    global _kernels
    kinds = sorted({_kernel_kind(job.config) for job in plan.jobs if not job.up_to_date})
    if not kinds:
        return
    if _started is not None:
        try:
            _kernels = (_started.submit(_load_kernels, kinds), kinds)
            return
        except Exception:  # noqa: BLE001 - loky's errors of a broken pool: compiled here instead
            stop_workers()
    _load_kernels(kinds)


def wait_for_kernels() -> None:
    """Before a launch's first job: wait for the worker that :func:`compile_kernels` gave the
    kernels to (the other workers load them from the cache in their first job); if it failed
    or its pool broke, compile them in this process (which raises the compile's own error, if
    that is what it was)."""
    global _kernels
    if _kernels is None:
        return
    compiling, kinds = _kernels
    _kernels = None
    try:
        compiling.result()
    except Exception:  # noqa: BLE001 - whatever the worker met, this process meets it again or compiles
        _load_kernels(kinds)


def _kernel_kind(config: dict) -> tuple[bool, str]:
    """(sampled-data control, solver method) of a job's config: what its kernels depend on."""
    sampled = config.get("controller", {}).get("sample_time") is not None
    from eha import SolverSettings

    # a job config leaves out the default method (config._NEUTRAL)
    method = str(config.get("solver", {}).get("method", SolverSettings.method))
    return sampled, "rodas" if sampled else method


def _load_kernels(kinds: Sequence[tuple[bool, str]]) -> int:
    """Compile or load the kernels of each (sampled-data control, solver method) kind, and
    the recording's; returns the process's pid."""
    from eha.simulator import compile_kernels as compile_eha

    for sampled, method in kinds:
        compile_eha(sampled=sampled, method=method)
    if kinds:
        from .recording import compile_thinning

        compile_thinning()
    return os.getpid()


#: The worker pool :func:`start_workers` started, until the launch takes it over, and the
#: futures of its workers' preparation (each gives the worker's pid).
_started: Any = None
_preparing: list[Any] = []
#: The kernels a worker of that pool compiles or loads for the launch (:func:`compile_kernels`):
#: the future of its task and the kinds of kernels.
_kernels: tuple[Any, list[tuple[bool, str]]] | None = None


def start_workers(launcher: Mapping[str, Any]) -> None:
    """Start the workers of Hydra's joblib launcher now, each importing what a job imports.

    They start while this process plans the sweep, takes its locks and starts Hydra's app
    (5-7 s for the paper's grid before the launcher's first job; one of them loads the kernels
    meanwhile, :func:`compile_kernels`), instead of after it: a worker's start and imports take
    3-4 s more before its first job. The launch
    then gets these processes, since joblib reuses a worker pool of the same settings.
    ``launcher`` is the sweep's ``hydra.launcher``; nothing is started for another launcher,
    for ``n_jobs: 1`` (joblib runs the jobs in this process) or if its settings do not resolve.
    """
    global _started
    if launcher.get("_target_") != JOBLIB_LAUNCHER or _started is not None:
        return
    from hydra_plugins.hydra_joblib_launcher._core import process_joblib_cfg
    from joblib import Parallel
    from joblib._parallel_backends import LokyBackend

    try:
        # the launcher's own steps (JoblibLauncher's keyword arguments, then _core.launch)
        settings = {key: value for key, value in OmegaConf.to_container(launcher, resolve=True).items()
                    if key != "_target_"}
        settings["backend"] = "loky"
        process_joblib_cfg(settings)
        with Parallel(**settings) as parallel:
            if not isinstance(parallel._backend, LokyBackend):
                return
            pool = parallel._backend._workers
    except Exception:  # noqa: BLE001 - an early start is an optimisation; the launch starts its own
        return
    _started = pool
    _on_each_early_worker(_prepare_worker)


def _on_each_early_worker(task: Callable[..., int], *args: Any) -> None:
    """Hand the early pool ``task(*args)`` once per worker, best effort: a pool that broke (a
    worker killed before the launch) is stopped, and the launch starts a pool of its own."""
    if _started is None:
        return
    try:
        _preparing.extend(_started.submit(task, *args) for _ in range(_started._max_workers))
    except Exception:  # noqa: BLE001 - loky's errors of a broken pool
        stop_workers()


def stop_workers() -> None:
    """Stop, at once, the workers :func:`start_workers` started for a launch that will not run
    (a bad override, a busy folder, every job up to date); nothing once the launch ran."""
    global _started, _kernels
    _kernels = None
    if _started is not None:
        _started.shutdown(wait=False, kill_workers=True)
        _started = None
        _preparing.clear()


def launch_takes_workers() -> None:
    """The launch is about to run: the workers :func:`start_workers` started are its now."""
    global _started
    _started = None
    _preparing.clear()


def _prepare_worker() -> int:
    """In a worker process: import the modules a job runs (about 2.6 s), and scan Hydra's
    plugins, before its first job. Scanned before any job's arguments are unpickled, the
    plugins' config classes that the arguments name are those the scan imported: the configs
    composed from them pickle (:class:`_Composition`)."""
    import hydra_plugins.hydra_joblib_launcher._core  # noqa: F401 - the task joblib unpickles
    from . import callbacks, job, recording  # noqa: F401

    Plugins.instance()

    job._import_first_use_modules(None)
    return os.getpid()


def clean_stale(plan: Plan, *, up_to_date_only: bool, wait: float = 0.0) -> None:
    """Remove the stale temporary files of a killed write from the folders of the plan's jobs
    and from their sweep's store of validations.

    Before a launch, only the up-to-date jobs' folders need it (``up_to_date_only``): they are
    not launched, and a launched job removes its own. After a launch that was stopped (a full
    disk, Ctrl-C), every job's: a job killed mid-write with the sweep leaves its temporary files
    behind. A folder is cleaned under its job lock; one whose lock is still held after
    ``wait`` seconds in all (a killed job's child not yet gone) is left alone.
    """
    from .io import clean_stale_temps
    from .locks import FolderBusy, FolderLock
    from .validation import STORE

    # the store of validations only caches: a write it loses to this is done again
    for store in sorted({job.job_dir.parent / STORE for job in plan.jobs}):
        if store.is_dir():
            clean_stale_temps(store)
    deadline = time.monotonic() + wait
    for job in plan.jobs:
        if (job.up_to_date or not up_to_date_only) and any(job.job_dir.glob(".*.tmp")):
            try:
                with FolderLock(job.job_dir, "job", wait=max(0.0, deadline - time.monotonic())):
                    clean_stale_temps(job.job_dir)
            except (FolderBusy, OSError):
                continue


@contextlib.contextmanager
def planned_sweep(plan: Plan) -> Iterator[None]:
    """Within the block, Hydra's :class:`BasicSweeper` launches only ``plan``'s pending jobs
    and does not compose their configs a second time in this process, and the workers of
    Hydra's joblib launcher compose each set of group choices once (:class:`SweepConfigLoader`)."""
    up_to_date = {tuple(job.overrides) for job in plan.jobs if job.up_to_date}
    sweeper = _hydras_basic_sweeper()
    get_job_batch, validate = sweeper.get_job_batch, sweeper.validate_batch_is_legal

    def pending_batch(self: BasicSweeper) -> Sequence[Sequence[str]]:
        return [overrides for overrides in get_job_batch(self) if tuple(overrides) not in up_to_date]

    def validated_by_the_plan(self: BasicSweeper, batch: Sequence[Sequence[str]]) -> None:
        return None

    sweeper.get_job_batch = pending_batch
    sweeper.validate_batch_is_legal = validated_by_the_plan
    try:
        with _sweep_config_loader(plan.compositions):
            yield
    finally:
        sweeper.get_job_batch, sweeper.validate_batch_is_legal = get_job_batch, validate


@contextlib.contextmanager
def _sweep_config_loader(compositions: Mapping[str, bytes] | None = None) -> Iterator[None]:
    """Within the block, the workers of Hydra's joblib launcher compose their jobs' configs
    with a :class:`SweepConfigLoader` (the launcher hands its context's loader to each job),
    and run each job with :func:`pipeline.worker_job.execute_job`; they start with the
    planner's ``compositions`` (:attr:`pipeline.sweep.Plan.compositions`)."""
    launcher = Plugins.instance().class_name_to_class.get(JOBLIB_LAUNCHER)
    if launcher is None:  # the plugin is not installed
        yield
        return
    setup = launcher.setup

    # the workers' shared compositions (mode 0700: only this user's processes write there)
    shared = tempfile.TemporaryDirectory(prefix="eha-compositions-", ignore_cleanup_errors=True)
    for name, pickled in (compositions or {}).items():
        with contextlib.suppress(OSError):  # an optimisation: a worker composes what is not there
            (Path(shared.name) / name).write_bytes(pickled)

    def setup_with_sweep_loader(self: Any, *, hydra_context: HydraContext, task_function: Any,
                                config: DictConfig) -> None:
        context = HydraContext(config_loader=SweepConfigLoader.of(hydra_context.config_loader, shared.name),
                               callbacks=hydra_context.callbacks)
        setup(self, hydra_context=context, task_function=task_function, config=config)
        wait_for_kernels()  # Hydra's launch is next

    core = importlib.import_module(launcher.__module__.rpartition(".")[0] + "._core")
    hydras_execute_job, hydras_delayed = core.execute_job, core.delayed
    launcher.setup = setup_with_sweep_loader
    core.execute_job = worker_job.execute_job  # pickled by name: the workers run ours too
    core.delayed = _delayed_with_launch_arguments(hydras_delayed)
    try:
        yield
    finally:
        launcher.setup = setup
        core.execute_job, core.delayed = hydras_execute_job, hydras_delayed
        shared.cleanup()


def _delayed_with_launch_arguments(delayed: Callable[[Callable[..., Any]], Callable[..., Any]]
                                   ) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``joblib.delayed`` (``delayed``) for Hydra's joblib ``launch``, which calls
    ``delayed(execute_job)(idx, overrides, hydra_context, config, task_function,
    singleton_state)`` for each job: the call of :func:`pipeline.worker_job.execute_launched_job`
    instead, with the arguments every job shares in one
    :class:`~pipeline.worker_job.LaunchArguments` (pickled once for the launch)."""
    shared: list[worker_job.LaunchArguments] = []

    def delayed_job(function: Callable[..., Any]) -> Callable[..., Any]:
        if function is not worker_job.execute_job:
            return delayed(function)

        def call(idx: int, overrides: Sequence[str], *arguments: Any) -> tuple[Any, tuple[Any, ...], dict]:
            if not shared or not shared[0].same_as(*arguments):
                shared[:] = [worker_job.LaunchArguments(*arguments)]
            return worker_job.execute_launched_job, (idx, overrides, shared[0]), {}

        return call

    return delayed_job
