"""Wall time of the paper's grid (experiment=grid, one seed) on this machine's cores.

Runs ``python -m pipeline run experiment=grid seed=0`` into a fresh sweep folder (``name=bench_grid``
by default, deleted first, so that every job and validation is computed) and reports the elapsed time against the 100 s target, the
number of simulations, and, as the baseline measured in the same run, the sum of the jobs'
own wall times: what one worker would have needed, so the ratio is the parallel speed-up.

Then where the time went, from each job's ``timings_s`` (exclusive sections of its wall time:
simulations of the optimiser and of the best gains, validation on the held-out plants, the
optimiser's own work, the recording, the trajectory file, checksums, the rest of the job) and,
outside the jobs, the launch, split by the jobs' times on each worker (each job assigned to the
worker that fell idle last before it started, as ``bench_overhead.py gaps`` does): the sweep's
start (from the command's start to each worker's first job: imports, planning, Hydra's app,
the workers' start), between jobs (Hydra composing and starting each job, joblib's dispatch),
and the sweep's end (from each worker's last job to the command's end).

Two shares of it are not simulation: **of a job** (its own time and its launch between jobs,
over every job: what a longer sweep tends to), which the target (below 10 %) is of, and **of
the workers' time** (the sweep's start and end as well, ``workers x elapsed``).

Usage: ``python benchmarks/bench_grid.py [--name bench_grid] [extra overrides...]``
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from bench_overhead import by_worker  # beside this script


def launch_seconds(results: list[dict], workers: int, began: float, ended: float) -> tuple[float, float, float]:
    """The workers' time outside the jobs, s: (the sweep's start, between jobs, its end),
    from the jobs' start and end times (epoch s) and the command's ``began`` and ``ended``."""
    lanes = by_worker(results, workers)
    start = sum(lane[0][0] - began for lane in lanes) + (workers - len(lanes)) * (ended - began)
    between = sum(b[0] - a[1] for lane in lanes for a, b in zip(lane, lane[1:]))
    return start, between, sum(ended - lane[-1][1] for lane in lanes)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", default="bench_grid")
    parser.add_argument("--workers", type=int, default=2, help="the launcher's n_jobs (default 2)")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    cmd = [sys.executable, "-m", "pipeline", "run", "experiment=grid", "seed=0", f"name={args.name}", *args.overrides]
    shutil.rmtree(Path("outputs", args.name), ignore_errors=True)
    started, started_at = time.perf_counter(), time.time()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    elapsed = time.perf_counter() - started
    if proc.returncode != 0:
        print(proc.stdout[-2000:], proc.stderr[-4000:], sep="\n")
        return proc.returncode
    results = [json.loads(p.read_text()) for p in Path("outputs", args.name).glob("*/result.json")]
    job_time = sum(r["wall_time_s"] for r in results)
    evaluations = sum(r["evaluations"] for r in results)
    print(f"| jobs | simulations | elapsed (s) | sum of job times (s) | speed-up | ms per simulation (elapsed) |")
    print("|---:|---:|---:|---:|---:|---:|")
    print(f"| {len(results)} | {evaluations} | {elapsed:.1f} | {job_time:.1f} | {job_time / elapsed:.2f} "
          f"| {1e3 * elapsed / evaluations:.2f} |")
    print(f"target: at most 100 s -> {'met' if elapsed <= 100 else 'NOT met'}\n")

    parts: dict[str, float] = {}
    for r in results:
        for name, seconds in r.get("timings_s", {}).items():
            parts[name] = parts.get(name, 0.0) + seconds
    workers = args.workers
    start, between, end = launch_seconds(results, workers, started_at, started_at + elapsed)
    parts |= {"launch: the sweep's start": start, "launch: between jobs": between, "launch: the sweep's end": end}
    total = sum(parts.values())
    simulation = parts.get("simulation", 0.0) + parts.get("validation", 0.0)
    print(f"| where the {workers} workers' time went | s | share |")
    print("|---|---:|---:|")
    for name, seconds in sorted(parts.items(), key=lambda kv: -kv[1]):
        print(f"| {name} | {seconds:.1f} | {100 * seconds / total:.1f} % |")
    of_a_job = 100 * (1 - simulation / (job_time + between))
    print(f"\nnot simulation, of a job (its time and its launch between jobs): {of_a_job:.1f} % "
          f"(target < 10 % -> {'met' if of_a_job < 10 else 'NOT met'})")
    print(f"not simulation, of the workers' time (with the sweep's start and end): "
          f"{100 * (1 - simulation / total):.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
