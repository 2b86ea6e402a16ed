"""A sweep's overhead outside its jobs: the planner's time, and the workers' gaps between jobs.

    python benchmarks/bench_overhead.py plan experiment=grid seed=0 name=x   # planner, s (3 runs)
    python -m pipeline run experiment=grid 'seed=range(0,4)' particles=5 iterations=10 name=gap force=true
    python benchmarks/bench_overhead.py gaps outputs/gap                     # workers' gaps
    python benchmarks/bench_overhead.py worker experiment=grid seed=0 name=x # a job's Hydra steps

A gap is the time from one job's end (its ``finished_at``) to the start of the next job on
the same worker (``finished_at - wall_time_s``): the launcher's composition of the job's config,
Hydra's bookkeeping, the job's own setup. The jobs are assigned to the workers from their
times (each job to the worker that fell idle last before it started).
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path


def plan_seconds(args: list[str], repeats: int = 3) -> list[float]:
    """Wall times of :func:`pipeline.sweep.plan` for ``python -m pipeline run <args>``, s."""
    from pipeline import sweep

    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        sweep.plan("run", args)
        times.append(time.perf_counter() - started)
    return times


def by_worker(results: list[dict], workers: int) -> list[list[tuple[float, float]]]:
    """Each worker's (start, end) of its jobs in order, epoch s, from the jobs' results: each
    job to the worker that fell idle last before it started (the first ``workers`` jobs one
    to each)."""
    jobs = sorted((r["finished_at"] - r["wall_time_s"], r["finished_at"]) for r in results)
    lanes: list[list[tuple[float, float]]] = []
    for start, end in jobs:
        if len(lanes) < workers:
            lanes.append([(start, end)])
            continue
        ready = [lane for lane in lanes if lane[-1][1] <= start] or lanes
        max(ready, key=lambda lane: lane[-1][1]).append((start, end))
    return lanes


def gaps(root: Path, workers: int = 2) -> tuple[list[float], list[float], float]:
    """(gaps between jobs on a worker, s; jobs' wall times, s; the jobs' span, s) of a sweep folder."""
    lanes = by_worker([json.loads(p.read_text()) for p in root.glob("*/result.json")], workers)
    jobs = [job for lane in lanes for job in lane]
    between = [b[0] - a[1] for lane in lanes for a, b in zip(lane, lane[1:])]
    return between, [end - start for start, end in jobs], max(e for _, e in jobs) - min(s for s, _ in jobs)


def worker_seconds(args: list[str], rounds: int = 3) -> dict[str, list[float]]:
    """A worker's time a job outside its task, s: Hydra's ``execute_job`` and the pipeline's
    (:mod:`pipeline.worker_job`), alternating, on the jobs of ``python -m pipeline run <args>``.

    Each job is composed by the workers' :class:`pipeline.launch.SweepConfigLoader` (its group
    choices composed beforehand, as in a worker after its first job), run with the sweep's
    callbacks and a task that returns at once, in a temporary folder.
    """
    import os
    import tempfile

    from hydra import initialize_config_dir
    from hydra._internal.callbacks import Callbacks
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.singleton import Singleton
    from hydra.types import HydraContext, RunMode
    from hydra_plugins.hydra_joblib_launcher import _core

    from pipeline import launch, sweep, worker_job
    from pipeline.config import register_schemas

    register_schemas()
    cwd = os.getcwd()
    folder = tempfile.TemporaryDirectory(prefix="bench_worker_")
    os.chdir(folder.name)
    try:
        initialize_config_dir(config_dir=str(sweep.CONF_DIR), version_base="1.3")
        gh = GlobalHydra.instance()
        master = gh.hydra.compose_config("config", [*args, "hydra.mode=MULTIRUN"], run_mode=RunMode.MULTIRUN,
                                         with_log_configuration=False)
        params = [f"{k}={v}" for k, v in (master.hydra.sweeper.params or {}).items()]
        parser = OverridesParser.create(config_loader=gh.config_loader())
        (jobs,) = BasicSweeper.split_arguments(parser.parse_overrides(params + list(master.hydra.overrides.task)), None)
        context = HydraContext(config_loader=launch.SweepConfigLoader.of(gh.config_loader()),
                               callbacks=Callbacks(master))
        state = Singleton.get_state()
        ways = {"Hydra's execute_job": _core.execute_job, "pipeline.worker_job.execute_job": worker_job.execute_job}
        for overrides in jobs:  # every group choice composed once, as in a worker
            context.config_loader.load_sweep_config(master, list(overrides))
        times: dict[str, list[float]] = {name: [] for name in ways}
        for _ in range(rounds):
            for name, execute in ways.items():
                started = time.perf_counter()
                for idx, overrides in enumerate(jobs):
                    execute(idx, overrides, context, master, _return_at_once, state)
                times[name].append((time.perf_counter() - started) / len(jobs))
        return times
    finally:
        GlobalHydra.instance().clear()
        os.chdir(cwd)
        folder.cleanup()


def _return_at_once(cfg) -> dict:
    return {}


def main(argv: list[str]) -> int:
    if argv[:1] == ["plan"]:
        times = plan_seconds(argv[1:])
        print(f"plan {' '.join(argv[1:])}: median {statistics.median(times):.2f} s of {[round(t, 2) for t in times]}")
        return 0
    if argv[:1] == ["gaps"] and len(argv) >= 2:
        workers = int(argv[2]) if len(argv) > 2 else 2
        between, walls, span = gaps(Path(argv[1]), workers)
        busy = sum(walls) / (workers * span)
        print(f"{argv[1]}: {len(walls)} jobs, median job {statistics.median(walls):.2f} s; gap between jobs on a "
              f"worker: median {statistics.median(between):.3f} s, mean {statistics.mean(between):.3f} s; "
              f"workers busy in jobs {busy:.1%} of the jobs' span ({span:.1f} s)")
        return 0
    if argv[:1] == ["worker"]:
        for name, times in worker_seconds(argv[1:]).items():
            print(f"{name}: {1e3 * statistics.median(times):.1f} ms a job (median of {len(times)} rounds: "
                  f"{[round(1e3 * t, 1) for t in times]})")
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
