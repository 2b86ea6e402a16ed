"""A launch hands Hydra's sweeper the plan's pending jobs only, composed once."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from pipeline.launch import _hydras_basic_sweeper, clean_stale, planned_sweep
from pipeline import launch, sweep
from pipeline.sweep import Plan, PlannedJob
from test_cli import run_cli

TINY = ["particles=2", "iterations=2", "duration=0.5"]


def _plan(*jobs: tuple[str, bool]) -> Plan:
    return Plan("run", True, tuple(PlannedJob((o,), Path(o), "hash", done) for o, done in jobs), Path("."))


def test_the_sweeper_gets_the_pending_jobs_and_composes_nothing_within_the_block():
    sweeper = _hydras_basic_sweeper()(max_batch_size=None)
    sweeper.overrides, sweeper.batch_index = [[["seed=0"], ["seed=1"], ["seed=2"]]], 0
    with planned_sweep(_plan(("seed=0", True), ("seed=1", False))):
        # seed=2 is not in the plan: launched, the job itself checks whether it is up to date
        assert sweeper.get_job_batch() == [["seed=1"], ["seed=2"]]
        assert sweeper.validate_batch_is_legal([["no_such_key=1"]]) is None
    sweeper.batch_index = 0
    assert sweeper.get_job_batch() == [["seed=0"], ["seed=1"], ["seed=2"]]
    assert type(sweeper).validate_batch_is_legal.__name__ == "validate_batch_is_legal"


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob(".*.tmp"))


def test_stale_temporary_files_are_removed_from_folders_no_job_holds(tmp_path):
    done, stopped, running = (tmp_path / name for name in ("done", "stopped", "running"))
    for folder in (done, stopped, running):
        folder.mkdir()
        (folder / ".recording.rrd.abc123.tmp").write_bytes(b"half a recording")
        (folder / "result.json").write_text("{}")
    plan = Plan("run", True, (PlannedJob(("seed=0",), done, "h", True),
                              PlannedJob(("seed=1",), stopped, "h", False),
                              PlannedJob(("seed=2",), running, "h", False)), tmp_path)
    clean_stale(plan, up_to_date_only=True)  # before a launch: the launched jobs clean their own
    assert _temps(done) == [] and _temps(stopped) == _temps(running) == [".recording.rrd.abc123.tmp"]
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from pipeline.locks import FolderLock; "
        f"lock = FolderLock({str(running)!r}, 'job').acquire(); print('held', flush=True); time.sleep(30)")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        clean_stale(plan, up_to_date_only=False, wait=0.2)  # after a stopped launch: every job's
        assert _temps(stopped) == [] and _temps(running) == [".recording.rrd.abc123.tmp"]
    finally:
        holder.kill()
        holder.wait()
    clean_stale(plan, up_to_date_only=False, wait=0.2)
    assert _temps(running) == []
    assert all((folder / "result.json").exists() for folder in (done, stopped, running))


def test_a_grown_sweep_launches_only_its_new_job(tmp_path):
    first = run_cli(["run", "-m", "seed=0,1", *TINY, "name=grown"], tmp_path)
    assert first.returncode == 0, first.stderr
    again = run_cli(["run", "-m", "seed=0,1,2", *TINY, "name=grown"], tmp_path)
    assert again.returncode == 0, again.stderr
    assert "(2 skipped as up to date, 1 computed)" in again.stdout
    new = next((tmp_path / "outputs" / "grown").glob("*_s2"))
    # the launcher numbered it as the batch's only job, not as the third of three
    assert OmegaConf.load(new / ".hydra" / "hydra.yaml").hydra.job.num == 0


def test_the_launcher_compiles_the_kernels_its_jobs_run(tmp_path):
    # In a fresh process: after compile_kernels, the batch, trajectory, sampled-data and
    # recording kernels have their signatures (from numba's cache, warm in a test session), so
    # a worker that runs a job finds them in the cache instead of compiling them again.
    code = """
import dataclasses, json
from pipeline import launch, sweep
from eha import simulator
default = sweep.plan("run", ["-m", "seed=0,1", "name=default"])
sampled = sweep.plan("run", ["-m", "seed=0,1", "controller.sample_time=0.001", "name=sampled"])
rodas = sweep.plan("run", ["-m", "seed=0,1", "solver.method=rodas", "name=rodas"])
launch.compile_kernels(dataclasses.replace(default, jobs=default.jobs + sampled.jobs))
from pipeline import recording
kernels = [simulator._sse_batch_expm, simulator._sse_batch_sampled, simulator.integrate_expm,
           simulator.integrate_sampled, simulator._controls_at_samples, recording._thin_run]
rodas_kernels = [simulator._sse_batch_continuous, simulator.integrate]
print(json.dumps([len(k.signatures) for k in kernels + rodas_kernels]))
launch.compile_kernels(rodas)
print(json.dumps([len(k.signatures) for k in rodas_kernels]))
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    # solver.method=rodas's kernels only for a sweep whose jobs use it
    assert [json.loads(line) for line in proc.stdout.splitlines()[-2:]] == [[1, 1, 1, 1, 1, 1, 0, 0], [1, 1]]


_SET_STATE = """
import pickle
from hydra.core.hydra_config import HydraConfig
from hydra.core.plugins import Plugins
from hydra.core.singleton import Singleton
from hydra._internal.utils import create_config_search_path
from pipeline.launch import SweepConfigLoader

plugins = Plugins.instance()
state = Singleton.get_state()  # as the joblib launcher sends it: without the plugin registry
HydraConfig.instance().cfg = "this job's"
if {unpickle}:
    pickle.loads(pickle.dumps(SweepConfigLoader(create_config_search_path(None), launch='x')))  # as in a worker
Singleton.set_state(state)
print(Plugins.instance() is plugins, HydraConfig.instance().cfg != "this job's")
"""


def test_a_worker_keeps_its_plugin_registry_from_job_to_job():
    # Hydra's own set_state scans the installed plugins again for every job; a worker that has
    # unpickled the sweep's config loader keeps the registry it has, and takes the job's other
    # singletons from the state
    def run(unpickle: bool) -> list[str]:
        return subprocess.run([sys.executable, "-c", _SET_STATE.format(unpickle=unpickle)], capture_output=True,
                              text=True, check=True).stdout.split()

    assert run(False) == ["False", "True"]
    assert run(True) == ["True", "True"]


_FREEZE = """
import gc
from pipeline import job

job._freeze_heap()
frozen = gc.get_freeze_count()
garbage = [[]]
garbage[0].append(garbage)  # a cycle made after the first job's freeze
del garbage
job._freeze_heap()  # a later job's: nothing more is frozen, the cycle stays collectable
print(frozen > 100_000, gc.get_freeze_count() == frozen, gc.collect() >= 2)
"""


def test_a_worker_freezes_its_imports_once_and_later_garbage_stays_collectable():
    out = subprocess.run([sys.executable, "-c", _FREEZE], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["True", "True", "True"]


_FIRST_USE = """
import json, sys
from pipeline import job

names = ("scipy.stats", "scipy.optimize", "cmaes")
before = [name for name in names if name in sys.modules]
job._import_first_use_modules({algo!r})
print(json.dumps([before, [name for name in names if name in sys.modules]]))
"""


@pytest.mark.parametrize("algo, needed", [("pso", {"scipy.stats"}), ("de", {"scipy.stats", "scipy.optimize"}),
                                          ("cmaes", {"scipy.stats", "cmaes"})])
def test_a_worker_imports_what_its_jobs_import_lazily_before_forking(algo, needed):
    # the pipeline's import leaves scipy.stats (1 s) and the baselines' libraries out; a worker
    # imports them before forking a job's child, which would otherwise import them every time
    out = subprocess.run([sys.executable, "-c", _FIRST_USE.format(algo=algo)], capture_output=True, text=True,
                         check=True).stdout
    before, after = json.loads(out)
    assert before == []
    assert needed <= set(after)


def test_the_workers_start_only_for_a_sweep_with_a_job_to_run(tmp_path, monkeypatch):
    # a rerun of a finished sweep plans without workers importing beside it; a grown one
    # starts them once, at its first job to run
    assert run_cli(["run", "-m", "seed=0,1", *TINY, "name=ready"], tmp_path).returncode == 0
    monkeypatch.chdir(tmp_path)
    calls = []
    done = sweep.plan("run", ["-m", "seed=0,1", *TINY, "name=ready"], on_launcher=calls.append)
    assert done.skipped == 2 and calls == []
    grown = sweep.plan("run", ["-m", "seed=0,1,2", *TINY, "name=ready"], on_launcher=calls.append)
    assert grown.skipped == 2 and len(calls) == 1
    forced = sweep.plan("run", ["-m", "seed=0,1", *TINY, "name=ready", "force=true"], on_launcher=calls.append)
    assert forced.skipped == 0 and len(calls) == 2


_EARLY_WORKERS = """
import json, os, sys
from hydra.utils import instantiate
from joblib import Parallel, delayed
from hydra_plugins.hydra_joblib_launcher._core import process_joblib_cfg
from pipeline import launch, sweep
from pipeline.config import register_schemas

register_schemas()
base = sweep._compose("config", [])
launch.start_workers(base.hydra.launcher)
prepared = sorted(future.result() for future in launch._preparing)
started = sorted(launch._started._processes)
# what Hydra's joblib launcher then does (JoblibLauncher's keyword arguments, _core.launch)
settings = instantiate(base.hydra.launcher).joblib
settings["backend"] = "loky"
process_joblib_cfg(settings)
used = Parallel(**settings)(delayed(lambda: (os.getpid(), "scipy.stats" in sys.modules))() for _ in range(8))
print(json.dumps([prepared, started, sorted({pid for pid, _ in used}), all(ready for _, ready in used)]))
"""


def test_the_workers_started_during_planning_are_the_ones_the_launch_uses():
    # started with the sweep's launcher settings, the pool is the one joblib hands Hydra's
    # launcher: its jobs run in these processes, their imports done, not in a second pool
    out = subprocess.run([sys.executable, "-c", _EARLY_WORKERS], capture_output=True, text=True, check=True).stdout
    prepared, started, used, imported = json.loads(out.splitlines()[-1])
    assert len(started) == 2 and set(prepared) <= set(started)
    assert set(used) <= set(started) and imported


_EARLY_KERNELS = """
import json, os
from pipeline import launch, sweep
from eha import simulator

plan = sweep.plan("run", ["-m", "seed=0,1", "name=early"], on_launcher=launch.start_workers)
launch.compile_kernels(plan)
{kill}
compiler = None if {killed} else launch._kernels[0].result()  # the pid of the worker that compiled them
here = [len(simulator._sse_batch_expm.signatures), len(simulator.integrate_expm.signatures)]
launch.wait_for_kernels()


def probe(meeting):
    # each probe waits until both workers hold one, so the compiler answers one of them
    import time
    from eha import simulator
    open(os.path.join(meeting, str(os.getpid())), "w").close()
    deadline = time.monotonic() + 120
    while len(os.listdir(meeting)) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    return os.getpid(), len(simulator._sse_batch_expm.signatures), len(simulator.integrate_expm.signatures)


os.mkdir("meeting")
futures = [] if {killed} else [launch._started.submit(probe, os.path.abspath("meeting")) for _ in range(2)]
probes = [future.result() for future in futures]
print(json.dumps([compiler, sorted(launch._started._processes), here, probes, launch._kernels is None,
                  [len(simulator._sse_batch_expm.signatures), len(simulator.integrate_expm.signatures)]]))
"""


def _early_kernels(tmp_path, killed: bool) -> list:
    kill = "import signal; [os.kill(pid, signal.SIGKILL) for pid in list(launch._started._processes)]" if killed else ""
    proc = subprocess.run([sys.executable, "-c", _EARLY_KERNELS.format(kill=kill, killed=killed)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.splitlines()[-1])


def test_an_early_worker_compiles_the_kernels_before_the_first_job(tmp_path):
    # the launching process goes on starting the launch meanwhile, and compiles nothing itself
    compiler, started, here, probes, done, after = _early_kernels(tmp_path, killed=False)
    assert compiler in started and here == [0, 0] and done and after == [0, 0]
    assert {pid for pid, *_ in probes} == set(started)
    assert all(signatures == [1, 1] for pid, *signatures in probes if pid == compiler)


def test_the_launching_process_compiles_the_kernels_if_the_workers_pool_broke(tmp_path):
    # kill -9 of the workers while one of them loads the kernels: the launch's pool will be
    # another one, and this process compiles (loads) them before it starts
    *_, done, after = _early_kernels(tmp_path, killed=True)
    assert done and after == [1, 1]


_KILLED_EARLY = """
import os, signal, time
from pipeline import launch, sweep

plan = sweep.plan("run", ["-m", "seed=0,1", "name=killed"], on_launcher=launch.start_workers)
pool = launch._started
os.kill(next(iter(pool._processes)), signal.SIGKILL)  # kill -9 of a worker before the launch
deadline = time.monotonic() + 30
while not pool._flags.broken and time.monotonic() < deadline:
    time.sleep(0.05)
launch.compile_kernels(plan)  # hands the broken pool the kernels' loading
print(bool(pool._flags.broken), launch._started is None, launch._preparing == [])
"""


def test_a_worker_killed_before_the_launch_drops_the_early_pool(tmp_path):
    # the early start is an optimisation: a broken pool is stopped, and the launch starts its own
    proc = subprocess.run([sys.executable, "-c", _KILLED_EARLY], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[-3:] == ["True", "True", "True"]


_NO_WORKERS = """
from pipeline import launch, sweep
from pipeline.config import register_schemas

register_schemas()
launch.start_workers(sweep._compose("config", [{override!r}]).hydra.launcher)
print(launch._started is None and launch._preparing == [])
"""


@pytest.mark.parametrize("override", ["hydra/launcher=basic", "hydra.launcher.n_jobs=1"])
def test_no_workers_start_for_a_launcher_that_runs_its_jobs_in_this_process(override):
    out = subprocess.run([sys.executable, "-c", _NO_WORKERS.format(override=override)], capture_output=True,
                         text=True, check=True).stdout
    assert out.split()[-1] == "True"


_REFUSED_SWEEP = """
from pipeline import __main__ as cli, launch

started = []
start = launch.start_workers


def start_and_keep(launcher):
    start(launcher)
    started.append(launch._started)


cli.start_workers = start_and_keep
status = cli.main(["run", "-m", "algo=pso,nope", "particles=2", "iterations=2"])
(pool,) = started
for process in list(pool._processes.values()):
    process.join(timeout=20)
print(status, pool is not None, launch._started is None, any(p.is_alive() for p in pool._processes.values()))
"""


def test_a_sweep_refused_after_its_workers_started_stops_them():
    # the launcher's settings come with the sweep's first composition, a bad value of a later
    # job after it: the workers started in between are stopped, not left to the exit
    proc = subprocess.run([sys.executable, "-c", _REFUSED_SWEEP], capture_output=True, text=True)
    assert "nope" in proc.stderr and "pso" in proc.stderr, proc.stderr
    assert proc.stdout.split() == ["2", "True", "True", "False"], proc.stdout + proc.stderr


def test_the_joblib_launcher_waits_for_the_kernels_before_it_launches(monkeypatch):
    # compile_kernels may have handed them to an early worker: Hydra's launch of the first job
    # comes after the launcher's setup, which waits for it
    from hydra.core.plugins import Plugins
    from hydra.types import HydraContext

    waits = []
    monkeypatch.setattr(launch, "wait_for_kernels", lambda: waits.append("waited"))
    joblib = Plugins.instance().class_name_to_class[launch.JOBLIB_LAUNCHER]
    with launch.planned_sweep(Plan("run", True, (), Path("."))):
        joblib().setup(hydra_context=HydraContext(config_loader=None, callbacks=None), task_function=None,
                       config=None)
    joblib().setup(hydra_context=HydraContext(config_loader=None, callbacks=None), task_function=None, config=None)
    assert waits == ["waited"]


def test_the_workers_share_compositions_in_a_private_folder_for_the_launch_only(monkeypatch):
    from hydra._internal.config_loader_impl import ConfigLoaderImpl
    from hydra._internal.utils import create_config_search_path
    from hydra.core.plugins import Plugins
    from hydra.types import HydraContext

    joblib = Plugins.instance().class_name_to_class[launch.JOBLIB_LAUNCHER]
    loaders = []
    monkeypatch.setattr(joblib, "setup",
                        lambda self, *, hydra_context, **kw: loaders.append(hydra_context.config_loader))
    hydras = ConfigLoaderImpl(config_search_path=create_config_search_path(None))
    with launch.planned_sweep(Plan("run", True, (), Path("."))):
        joblib().setup(hydra_context=HydraContext(config_loader=hydras, callbacks=None), task_function=None,
                       config=None)
        [loader] = loaders
        shared = Path(loader.shared)
        assert isinstance(loader, launch.SweepConfigLoader) and shared.is_dir()
        assert shared.stat().st_mode & 0o777 == 0o700
        (shared / "a.pickle").write_bytes(b"a composition")
    assert not shared.exists()


_COUNTED_SWEEP = """
import sys
from pipeline import __main__ as cli, launch

composed = []
load_configuration = launch.SweepConfigLoader.load_configuration


def counted(self, *args, **kwargs):
    composed.append(kwargs.get("overrides"))
    return load_configuration(self, *args, **kwargs)


launch.SweepConfigLoader.load_configuration = counted
status = cli.main(["run", "-m", *sys.argv[1:]])
print("composed", status, len(composed))
"""


SHARED_SWEEPS = [
    # -m alone: Hydra's app adds hydra.mode=MULTIRUN to the jobs' overrides
    ["controller=csmc,msmc", "algo=pso,gsa"],
    # a preset's hydra.mode, Hydra's own overrides on the command line and from -v
    ["experiment=grid", "controller=csmc,msmc", "algo=pso", "seed=0,1", "hydra.job.chdir=false", "-v"],
]


@pytest.mark.parametrize("args", SHARED_SWEEPS, ids=[" ".join(a) for a in SHARED_SWEEPS])
def test_the_workers_start_from_the_planners_compositions(tmp_path, args):
    # one worker, in this process (joblib's n_jobs=1): what it composes is counted here
    sweep_args = [*args, *TINY, "name=shared", "hydra.launcher.n_jobs=1"]
    out = subprocess.run([sys.executable, "-c", _COUNTED_SWEEP, *sweep_args], cwd=tmp_path, capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-3:] == ["composed", "0", "0"]  # 4 jobs, none composed again
    assert len(list((tmp_path / "outputs" / "shared").glob("*/result.json"))) == 4
