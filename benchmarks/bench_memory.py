"""Peak memory of one tuning job against the number of iterations it logs.

Each case runs ``python -m pipeline run`` (one job, population recording on) as a child
process in a scratch folder and reads the child's peak resident set size from ``os.wait4``
(``ru_maxrss``, the child's own high-water mark). The job streams each iteration's
population into the ``.rrd`` file sink and the optimiser keeps no population history, so the
peak should not grow with the iteration count even though the recording does.

Usage::

    .venv/bin/python benchmarks/bench_memory.py            # 25x50 and 25x500, duration 1 s
    .venv/bin/python benchmarks/bench_memory.py --paper    # adds 25x50 at the paper's 8 s

Prints one line per case and a verdict; exit status 1 if the 500-iteration peak exceeds the
50-iteration peak by more than ``--tolerance-mb`` (default 40 MB).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def run_case(particles: int, iterations: int, duration: float, record: bool = True) -> dict:
    """Run one job in a fresh process; return its peak RSS (MB), wall time and file sizes."""
    with tempfile.TemporaryDirectory(prefix="bench_memory_") as tmp:
        job_dir = Path(tmp) / "job"
        cmd = [sys.executable, "-m", "pipeline", "run", f"particles={particles}",
               f"iterations={iterations}", f"duration={duration}", f"record_population={str(record).lower()}",
               "name=bench", f"hydra.run.dir={job_dir}", "hydra/job_logging=disabled"]
        env = {k: v for k, v in os.environ.items() if k != "EHA_SWEEP_PLAN"}
        started = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=tmp, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - started
        proc.returncode = os.waitstatus_to_exitcode(status)
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err}")
        rrd = job_dir / "recording.rrd"
        return {
            "particles": particles, "iterations": iterations, "duration": duration, "record": record,
            # Linux reports ru_maxrss in KiB.
            "peak_rss_mb": usage.ru_maxrss / 1024.0,
            "rrd_mb": rrd.stat().st_size / 2**20,
            "wall_s": wall,
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1.0, help="simulated seconds per run")
    parser.add_argument("--paper", action="store_true", help="also run 25x50 at duration 8 s")
    parser.add_argument("--tolerance-mb", type=float, default=40.0)
    args = parser.parse_args(argv)

    # Warm-up: numba compiles the simulator on the first run of a fresh cache.
    run_case(2, 1, args.duration)
    cases = [(25, 50, args.duration, False), (25, 50, args.duration, True), (25, 500, args.duration, True)]
    if args.paper:
        cases.append((25, 50, 8.0, True))
    rows = []
    for particles, iterations, duration, record in cases:
        row = run_case(particles, iterations, duration, record)
        rows.append(row)
        print(f"{particles:3d} x {iterations:4d}  duration {duration:4.1f} s  record_population={str(record):5s}  "
              f"peak RSS {row['peak_rss_mb']:7.1f} MB  recording.rrd {row['rrd_mb']:6.2f} MB  "
              f"wall {row['wall_s']:6.1f} s", flush=True)
    short = next(r for r in rows if r["iterations"] == 50 and r["record"] and r["duration"] == args.duration)
    long = next(r for r in rows if r["iterations"] == 500)
    growth = long["peak_rss_mb"] - short["peak_rss_mb"]
    ok = growth <= args.tolerance_mb
    print(f"peak RSS growth from 50 to 500 iterations: {growth:+.1f} MB "
          f"(recording grew {long['rrd_mb'] - short['rrd_mb']:+.2f} MB); "
          f"{'bounded' if ok else 'NOT bounded'} (tolerance {args.tolerance_mb:g} MB)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
