"""A sweep's overhead outside its jobs: the planner's time, and the workers' gaps between jobs.

    python benchmarks/bench_overhead.py plan experiment=grid seed=0 name=x   # planner, s (3 runs)
    python -m pipeline run experiment=grid 'seed=range(0,4)' particles=5 iterations=10 name=gap force=true
    python benchmarks/bench_overhead.py gaps outputs/gap                     # workers' gaps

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


def gaps(root: Path, workers: int = 2) -> tuple[list[float], list[float], float]:
    """(gaps between jobs on a worker, s; jobs' wall times, s; the jobs' span, s) of a sweep folder."""
    jobs = []
    for path in root.glob("*/result.json"):
        result = json.loads(path.read_text())
        jobs.append((result["finished_at"] - result["wall_time_s"], result["finished_at"]))
    jobs.sort()
    idle_since: list[float] = []
    out = []
    for start, end in jobs:
        if len(idle_since) < workers:
            idle_since.append(end)
            continue
        ready = [i for i, t in enumerate(idle_since) if t <= start] or list(range(len(idle_since)))
        worker = max(ready, key=lambda i: idle_since[i])
        out.append(start - idle_since[worker])
        idle_since[worker] = end
    return out, [end - start for start, end in jobs], max(e for _, e in jobs) - min(s for s, _ in jobs)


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
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
