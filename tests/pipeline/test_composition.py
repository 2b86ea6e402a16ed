"""The fast compositions give what Hydra's own give: the planner's (one composition of a
sweep's group choices, its values set and put back, the job config converted key by key) and
the joblib workers' (:class:`pipeline.launch.SweepConfigLoader`)."""

from __future__ import annotations

import dataclasses
import json
import pickle
import random
from pathlib import Path

import pytest
from hydra import initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.types import RunMode
from omegaconf import OmegaConf, open_dict, read_write

from pipeline import launch, sweep, worker_job
from pipeline.config import config_hash, hash_job_config, job_config, register_schemas, without_neutral_keys
from test_cli import run_cli

PRESETS = sorted(p.stem for p in (sweep.CONF_DIR / "experiment").glob("*.yaml"))
#: Sweeps beyond the presets: a value that is an interpolation, values swept beside group
#: choices, a list value, ``+`` and ``++`` overrides, Hydra's own keys (a folder named by
#: ``hydra.job.override_dirname``), another group choice, a single run.
MIXES = [
    ["-m", "experiment=smoke", "controller.phi=0.5,2.0", "disturbance=${ensemble.load.1}",
     "hydra.sweep.subdir=${hydra.job.override_dirname}", "hydra.job.config.override_dirname.exclude_keys=[name]"],
    ["-m", "experiment=table2", "seed=0", "budget=i5_t10", "algo=de,cmaes"],
    ["-m", "experiment=smoke", "++disturbance=5000.0", "controller.bounds.K=[0,500]"],
    ["-m", "experiment=smoke", "algo=pso", "+algo.options.c1=1.5", "particles=3,4"],
    ["-m", "experiment=smoke", "++seed=7", "hydra.sweep.subdir=${hydra.job.override_dirname}"],
    ["-m", "experiment=smoke", "++controller.sample_time=0.001", "seed=3"],
    ["-m", "experiment=smoke", "objective=mean,cvar", "ensemble.n_plants=2",
     "hydra.sweep.subdir=${hydra.job.override_dirname}"],
    ["-m", "seed=0,1", "particles=3", "iterations=2", "controller=csmc_fair", "hydra.launcher.n_jobs=1"],
    ["seed=4", "particles=3", "name=single"],
]
SWEEPS = [["-m", f"experiment={name}", "seed=0,1"] for name in PRESETS] + MIXES


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # plan() creates nothing, but its folders are relative


def _straightforward_job_config(cfg) -> dict:
    """job_config as it was written before it converted key by key: a masked copy of all but
    hydra, converted whole, then the bookkeeping keys and neutral values dropped."""
    container = OmegaConf.to_container(
        OmegaConf.masked_copy(cfg, [k for k in cfg.keys() if k != "hydra"]), resolve=True)
    for key in ("force", "gains", "name", "experiment", "budget", "validation", "runner"):
        container.pop(key, None)
    return without_neutral_keys(container)


def _sample(jobs: list, n: int = 6) -> list:
    """A few jobs of a sweep: the first two, the last, and some in between (seeded)."""
    if len(jobs) <= n:
        return list(jobs)
    rest = random.Random(len(jobs)).sample(range(2, len(jobs) - 1), n - 3)
    return [jobs[i] for i in sorted({0, 1, *rest, len(jobs) - 1})]


@pytest.mark.parametrize("args", SWEEPS, ids=[" ".join(a) for a in SWEEPS])
def test_the_planner_gives_each_job_what_its_own_composition_gives(args):
    p = sweep.plan("run", args)
    register_schemas()
    try:
        for job in _sample(list(p.jobs)):
            cfg = sweep._compose("config", list(job.overrides))  # Hydra's own, of this job alone
            expected = _straightforward_job_config(cfg)
            assert job_config(cfg) == expected
            assert job.config == expected
            assert job.config_hash == config_hash(cfg) == hash_job_config(expected)
            folder = (Path(str(cfg.hydra.sweep.dir)) / str(cfg.hydra.sweep.subdir) if p.multirun
                      else Path(str(cfg.hydra.run.dir)))
            assert job.job_dir == folder
    finally:
        GlobalHydra.instance().clear()


def test_a_lent_composition_is_put_back_as_it_was():
    register_schemas()
    compositions = sweep.Compositions("config")
    try:
        with compositions.job(["experiment=smoke", "controller=csmc", "algo=pso"]) as cfg:
            before = OmegaConf.to_yaml(cfg)
        with compositions.job(["experiment=smoke", "controller=csmc", "algo=pso", "seed=5",
                               "disturbance=${ensemble.load.1}", "controller.phi=3"]) as cfg:
            assert (cfg.seed, cfg.disturbance, cfg.controller.phi) == (5, 15000.0, 3.0)
            assert "seed=5" in cfg.hydra.job.override_dirname
        with pytest.raises(ValueError):
            with compositions.job(["experiment=smoke", "controller=csmc", "algo=pso", "seed=6"]) as cfg:
                raise ValueError("a job refused halfway")
        with compositions.job(["experiment=smoke", "controller=csmc", "algo=pso"]) as cfg:
            assert OmegaConf.to_yaml(cfg) == before
    finally:
        GlobalHydra.instance().clear()


def _master_and_jobs(args: list[str]):
    """The launch config of ``python -m pipeline run -m <args>`` and its jobs' overrides, as
    Hydra's multirun and basic sweeper form them."""
    initialize_config_dir(config_dir=str(sweep.CONF_DIR), version_base="1.3")
    gh = GlobalHydra.instance()
    master = gh.hydra.compose_config("config", args, run_mode=RunMode.MULTIRUN, with_log_configuration=False)
    if master.hydra.mode is None:  # -m without a preset's hydra.mode: Hydra adds the override
        master = gh.hydra.compose_config("config", [*args, "hydra.mode=MULTIRUN"], run_mode=RunMode.MULTIRUN,
                                         with_log_configuration=False)
    params = [f"{k}={v}" for k, v in (master.hydra.sweeper.params or {}).items()]
    parser = OverridesParser.create(config_loader=gh.config_loader())
    (jobs,) = BasicSweeper.split_arguments(parser.parse_overrides(params + list(master.hydra.overrides.task)), None)
    return gh.config_loader(), master, jobs


def _as_launched(cfg, idx: int) -> str:
    """The YAML of a job's config once the joblib launcher has numbered it (execute_job)."""
    with open_dict(cfg):
        cfg.hydra.job.id = f"{cfg.hydra.job.name}_{idx}"
        cfg.hydra.job.num = idx
    return OmegaConf.to_yaml(cfg)


WORKER_SWEEPS = [
    ["experiment=grid", "seed=0", "name=x"],
    ["experiment=table2", "seed=0,1", "hydra.verbose=true", "hydra.job.config.override_dirname.exclude_keys=[seed]"],
    *[[a for a in args if a != "-m"] for args in MIXES if "-m" in args],
]


@pytest.mark.parametrize("args", WORKER_SWEEPS, ids=[" ".join(a) for a in WORKER_SWEEPS])
def test_the_workers_loader_gives_the_config_hydras_own_gives(args, monkeypatch):
    register_schemas()
    monkeypatch.setenv("EHA_SWEEP_PID", "12345")  # what a launch sets, and ray.yaml reads
    # every job by the loader's own path: its fallback on Hydra's composition would give the
    # same config, only composed again for every job
    fallbacks = []
    cached = launch.SweepConfigLoader._load_from_cache

    def cached_or_recorded(self, *args):
        try:
            return cached(self, *args)
        except Exception as exc:
            fallbacks.append(exc)
            raise

    monkeypatch.setattr(launch.SweepConfigLoader, "_load_from_cache", cached_or_recorded)
    try:
        hydras, master, jobs = _master_and_jobs(args)
        ours = launch.SweepConfigLoader.of(hydras)
        # a worker's jobs one after the other: the first of its group choices composes, the
        # next ones are set on copies (each job twice: a copy is not changed by the next)
        for idx, overrides in enumerate(_sample(jobs, 8) * 2):
            expected = hydras.load_sweep_config(master, list(overrides))
            got = ours.load_sweep_config(master, list(overrides))
            assert _as_launched(got, idx) == _as_launched(expected, idx)
            assert OmegaConf.is_struct(got) and not OmegaConf.is_readonly(got.hydra)
            assert list(got.hydra.overrides.task) == list(overrides)
        assert fallbacks == []
    finally:
        GlobalHydra.instance().clear()


def test_a_worker_takes_the_compositions_another_worker_of_the_launch_shared(tmp_path, monkeypatch):
    register_schemas()
    monkeypatch.setenv("EHA_SWEEP_PID", "12345")
    composed = []
    load_configuration = launch.SweepConfigLoader.load_configuration

    def counted(self, *args, **kwargs):
        composed.append(kwargs.get("overrides"))
        return load_configuration(self, *args, **kwargs)

    monkeypatch.setattr(launch.SweepConfigLoader, "load_configuration", counted)
    try:
        hydras, master, jobs = _master_and_jobs(["experiment=table2", "seed=0"])
        first = launch.SweepConfigLoader.of(hydras, str(tmp_path))
        jobs = _sample(jobs, 6)
        for overrides in jobs:
            first.load_sweep_config(master, list(overrides))
        groups = len(launch._CACHE.composed)
        assert len(composed) == groups > 1 and len(list(tmp_path.glob("*.pickle"))) == groups
        # another worker of the launch: the same loader unpickled, a cache of its own
        monkeypatch.setattr(launch, "_CACHE", launch._WorkerCache())
        second = pickle.loads(pickle.dumps(first))
        for idx, overrides in enumerate(jobs):
            expected = hydras.load_sweep_config(master, list(overrides))
            assert _as_launched(second.load_sweep_config(master, list(overrides)), idx) == _as_launched(expected, idx)
        assert len(composed) == groups  # nothing composed again
        # a shared file it cannot read: it composes that one itself
        monkeypatch.setattr(launch, "_CACHE", launch._WorkerCache())
        for path in tmp_path.glob("*.pickle"):
            path.write_bytes(b"not a pickle")
        third = pickle.loads(pickle.dumps(first))
        got = third.load_sweep_config(master, list(jobs[0]))
        assert _as_launched(got, 0) == _as_launched(hydras.load_sweep_config(master, list(jobs[0])), 0)
        assert len(composed) == groups + 1
    finally:
        GlobalHydra.instance().clear()


#: ... and values a typed node converts (an integer for a float), on a top-level key and below one
TASK_SWEEPS = [*WORKER_SWEEPS[:4], ["disturbance=10500,2e4", "plant.u_max=1,0.001", "particles=2"]]


@pytest.mark.parametrize("args", TASK_SWEEPS, ids=[" ".join(a) for a in TASK_SWEEPS])
def test_a_jobs_task_config_made_from_its_composition_is_the_copy_hydra_would_make(args, monkeypatch):
    monkeypatch.setenv("EHA_SWEEP_PID", "12345")
    register_schemas()
    masked = []
    monkeypatch.setattr(worker_job, "masked_task_config",
                        lambda cfg: masked.append(cfg) or OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]))
    try:
        hydras, master, jobs = _master_and_jobs(args)
        ours = launch.SweepConfigLoader.of(hydras)
        for overrides in _sample(jobs, 6) * 2:
            expected = hydras.load_sweep_config(master, list(overrides))
            with read_write(expected), open_dict(expected):
                del expected["hydra"]  # Hydra's run_job: a deep copy, less the hydra node
            got = ours.load_sweep_config(master, list(overrides))
            task = worker_job.task_config(got)
            assert all(m is not got for m in masked)  # copied from the composition's, not from this config
            assert OmegaConf.to_yaml(task) == OmegaConf.to_yaml(expected)
            assert OmegaConf.is_struct(task) == OmegaConf.is_struct(expected)
            assert OmegaConf.is_readonly(task) == OmegaConf.is_readonly(expected)
            with open_dict(task):
                task.seed = 12345  # the task's config is its own
            assert got.seed != 12345
        assert 0 < len(masked) <= len(launch._CACHE.composed)  # one masked copy a composition
        worker_job.task_config(got)  # a second time: offered once, then masked
        assert masked[-1] is got
    finally:
        GlobalHydra.instance().clear()


def test_a_composition_is_copied_by_pickle_and_by_a_deep_copy_where_pickle_cannot_name_a_class():
    @dataclasses.dataclass
    class Local:  # pickle names a class by its module and name: a local one it cannot
        gain: float = 1.0

    register_schemas()
    try:
        _, master, _ = _master_and_jobs(["seed=0"])
        for config, pickles in ((master, True), (OmegaConf.structured(Local), False)):
            composition = launch._Composition(config)
            assert (composition.pickled is not None) == pickles
            first, second = composition.copy(), composition.copy()
            assert first is not config and first is not second
            assert OmegaConf.to_yaml(first) == OmegaConf.to_yaml(config)
            assert OmegaConf.get_type(first) is OmegaConf.get_type(config)
            assert OmegaConf.is_struct(first) == OmegaConf.is_struct(config)
            with open_dict(first):
                first.seed = 9  # a copy's values are its own
            assert "seed" not in config or config.seed == 0
    finally:
        GlobalHydra.instance().clear()


def test_a_failure_of_the_cached_path_is_said_once_and_the_job_composed_by_hydra(monkeypatch, capsys):
    register_schemas()

    def broken(self, *args):
        raise RuntimeError("a cached path that fails")

    monkeypatch.setattr(launch.SweepConfigLoader, "_load_from_cache", broken)
    monkeypatch.setattr(launch, "_warned", False)
    try:
        hydras, master, jobs = _master_and_jobs(["seed=0,1", "particles=2"])
        ours = launch.SweepConfigLoader.of(hydras)
        for idx, overrides in enumerate(jobs):
            got = ours.load_sweep_config(master, list(overrides))
            assert _as_launched(got, idx) == _as_launched(hydras.load_sweep_config(master, list(overrides)), idx)
    finally:
        GlobalHydra.instance().clear()
    assert capsys.readouterr().err.count("fell back on Hydra's own composition (RuntimeError: a cached path") == 1


def test_a_bad_override_fails_in_the_worker_as_hydras_own_composition_fails():
    register_schemas()
    try:
        hydras, master, _ = _master_and_jobs(["seed=0"])
        ours = launch.SweepConfigLoader.of(hydras)
        for overrides in (["partciles=3"], ["algo=nope"], ["seed=0,1"]):
            with pytest.raises(Exception) as theirs:
                hydras.load_sweep_config(master, overrides)
            with pytest.raises(type(theirs.value)) as mine:
                ours.load_sweep_config(master, overrides)
            assert str(mine.value) == str(theirs.value)
    finally:
        GlobalHydra.instance().clear()


def test_only_the_joblib_launcher_gets_the_loader_and_only_within_the_block():
    from hydra.core.plugins import Plugins

    joblib = Plugins.instance().class_name_to_class[launch.JOBLIB_LAUNCHER]
    setup = joblib.setup
    plan = sweep.Plan("run", True, (), Path("."))
    with launch.planned_sweep(plan):
        assert joblib.setup is not setup
    assert joblib.setup is setup


def test_a_sweeps_hydra_records_are_those_of_hydras_own_composition(tmp_path):
    """End to end: each computed job's .hydra/ files are what Hydra's own composition of the
    job gives (the joblib workers composed them with the SweepConfigLoader)."""
    args = ["seed=0,1,2", "algo=pso,gsa", "particles=2", "iterations=2", "duration=0.5", "name=records"]
    proc = run_cli(["run", "-m", *args], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "fell back on Hydra's own composition" not in proc.stderr  # the workers' cached path
    register_schemas()
    try:
        hydras, master, jobs = _master_and_jobs(args)
        folders = {}
        for overrides in jobs:
            cfg = hydras.load_sweep_config(master, list(overrides))
            folders[Path(str(cfg.hydra.sweep.dir)) / str(cfg.hydra.sweep.subdir)] = cfg
        assert len(folders) == 6
        for folder, cfg in folders.items():
            record = tmp_path / folder / ".hydra"
            launched = OmegaConf.load(record / "hydra.yaml").hydra
            _as_launched(cfg, int(launched.job.num))
            with open_dict(cfg):  # what run_job sets, in the launching process's folder
                cfg.hydra.runtime.output_dir = str(tmp_path / folder)
                cfg.hydra.runtime.cwd = str(tmp_path)
            task = OmegaConf.masked_copy(cfg, [k for k in cfg.keys() if k != "hydra"])
            assert (record / "config.yaml").read_text() == OmegaConf.to_yaml(task)
            assert (record / "hydra.yaml").read_text() == OmegaConf.to_yaml(OmegaConf.masked_copy(cfg, "hydra"))
            assert (record / "overrides.yaml").read_text() == OmegaConf.to_yaml(cfg.hydra.overrides.task)
            result = json.loads((tmp_path / folder / "result.json").read_text())
            assert result["config_hash"] == config_hash(cfg)
    finally:
        GlobalHydra.instance().clear()


def test_the_records_of_one_compositions_jobs_are_each_their_own(tmp_path, monkeypatch):
    from pipeline import callbacks

    register_schemas()
    monkeypatch.setenv("EHA_SWEEP_PID", "12345")
    try:
        # three jobs of one composition and one of another, one after the other in a worker
        hydras, master, jobs = _master_and_jobs(["experiment=table2", "controller=msmc", "algo=pso,gsa",
                                                 "budget=i5_t10", "seed=0,1,2", "hydra.verbose=true"])
        ours = launch.SweepConfigLoader.of(hydras)
        for idx, overrides in enumerate([*jobs[:3], jobs[3], jobs[2]]):
            cfg = ours.load_sweep_config(master, list(overrides))
            _as_launched(cfg, idx)
            with open_dict(cfg):
                cfg.hydra.runtime.output_dir = str(tmp_path / f"job{idx}")
            task = worker_job.task_config(cfg)
            callbacks.offer_record(cfg, task=task)
            callbacks.RecordJobConfig().on_job_start(config=cfg)
            record = tmp_path / f"job{idx}" / ".hydra"
            assert (record / "hydra.yaml").read_text() == OmegaConf.to_yaml(OmegaConf.masked_copy(cfg, "hydra"))
            assert (record / "config.yaml").read_text() == OmegaConf.to_yaml(task)
            assert (record / "overrides.yaml").read_text() == OmegaConf.to_yaml(cfg.hydra.overrides.task)
        # the composition's shared blocks were written out once and used again
        assert len({composition for composition, _ in callbacks._composition_text}) == 2
    finally:
        GlobalHydra.instance().clear()
