"""Compile time of the simulator's kernels, and the first run on a fresh clone, with numba's
own inliner, SSA reconstruction, liveness analysis and signature resolution against eha's
(``eha/_inlining.py``, ``_ssa.py``, ``_liveness.py``, ``_typing.py``), alternating, each in a
fresh process with an empty numba cache.

    python benchmarks/bench_compile.py               # the kernels a tuning job runs, 3 pairs
    python benchmarks/bench_compile.py --first-run   # the quick start's run on a fresh clone, 2 pairs
    python benchmarks/bench_compile.py --stock ssa   # numba's SSA only as the baseline

The kernels' machine code must be the same both ways; the benchmark compares the integrator's
assembly (up to the counter in its mangled name) and fails if it differs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_COMPILE = """
import hashlib, re, time
started = time.perf_counter()
from eha import SolverSettings
from eha.simulator import _INTEGRATORS, compile_kernels
compile_kernels()  # those of the default solver.method
seconds = time.perf_counter() - started
(asm,) = _INTEGRATORS[SolverSettings.method].inspect_asm().values()
asm = re.sub(r"B[0-9]+v[0-9]+B", "BvB", asm)  # the mangled names' counter of function identities
print(seconds, hashlib.sha256(asm.encode()).hexdigest())
"""

QUICK_START = ["-m", "pipeline", "run", "-m", "algo=pso,gsa,psogsa"]


#: eha's compile-time replacements of numba's passes, by name -> the variable that switches it off
PATCHES = {"inliner": "EHA_STOCK_INLINER", "ssa": "EHA_STOCK_SSA", "liveness": "EHA_STOCK_LIVENESS",
           "typing": "EHA_STOCK_TYPING"}


def _environment(stock: tuple[str, ...], cache: str, code: Path = ROOT) -> dict[str, str]:
    """The environment of a run of ``code``'s eha with an empty numba ``cache`` and numba's own
    passes for the ``stock`` ones of :data:`PATCHES`."""
    switches = {variable: "1" if name in stock else "0" for name, variable in PATCHES.items()}
    return dict(os.environ, NUMBA_CACHE_DIR=cache, **switches,
                PYTHONPATH=os.pathsep.join(filter(None, [str(code), os.environ.get("PYTHONPATH", "")])))


def compile_once(stock: tuple[str, ...]) -> tuple[float, str]:
    """(s to import eha and compile a job's kernels, hash of the integrator's assembly)."""
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", _COMPILE], env=_environment(stock, cache), check=True,
                             capture_output=True, text=True, cwd=ROOT).stdout.split()
    return float(out[0]), out[1]


def first_run_once(stock: tuple[str, ...]) -> float:
    """s of the quick start's ``python -m pipeline run -m algo=pso,gsa,psogsa`` in a fresh
    clone of HEAD, with an empty numba cache."""
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        env = _environment(stock, str(Path(tmp) / "numba"), clone)
        started = time.perf_counter()
        subprocess.run([sys.executable, *QUICK_START], env=env, cwd=clone, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--first-run", action="store_true", help="time the quick start's run on a fresh clone")
    parser.add_argument("--pairs", type=int, default=None, help="alternating stock/ours pairs (default 3, 2)")
    parser.add_argument("--stock", nargs="+", choices=sorted(PATCHES), default=sorted(PATCHES),
                        help="numba's own passes in the baseline (default: all of them)")
    args = parser.parse_args(argv)
    stock = tuple(args.stock)
    pairs = args.pairs or (2 if args.first_run else 3)
    times: dict[str, list[float]] = {"stock": [], "eha": []}
    hashes: set[str] = set()
    for _ in range(pairs):
        for label in ("stock", "eha"):
            if args.first_run:
                times[label].append(first_run_once(stock if label == "stock" else ()))
            else:
                seconds, digest = compile_once(stock if label == "stock" else ())
                times[label].append(seconds)
                hashes.add(digest)
            print(f"{label:>5}: {times[label][-1]:6.1f} s", flush=True)
    if len(hashes) > 1:
        print(f"the integrator's machine code differs with numba's own {'/'.join(stock)}: {sorted(hashes)}")
        return 1
    what = "first run on a fresh clone" if args.first_run else "import and compile"
    names = {"stock": f"numba's own {'/'.join(stock)}", "eha": "eha's passes"}
    for label, values in times.items():
        print(f"{what}, {names[label]}: median {statistics.median(values):.1f} s of "
              f"{[round(v, 1) for v in values]}")
    if hashes:
        print(f"integrator's assembly identical (sha256 {next(iter(hashes))[:12]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
