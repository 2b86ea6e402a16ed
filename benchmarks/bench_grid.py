"""Wall time of the paper's grid (experiment=grid, one seed) on this machine's cores.

Runs ``python -m pipeline run experiment=grid seed=0`` into a fresh sweep folder (``name=bench_grid``
by default, forced recomputation) and reports the elapsed time against the 5-minute target,
the number of simulations, and, as the baseline measured in the same run, the sum of the jobs'
own wall times: what one worker would have needed, so the ratio is the parallel speed-up.

Usage: ``python benchmarks/bench_grid.py [--name bench_grid] [extra overrides...]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", default="bench_grid")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    cmd = [sys.executable, "-m", "pipeline", "run", "experiment=grid", "seed=0", f"name={args.name}", "force=true",
           *args.overrides]
    started = time.perf_counter()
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
    print(f"target: under 300 s -> {'met' if elapsed < 300 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
