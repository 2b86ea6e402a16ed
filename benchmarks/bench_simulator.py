"""Speed and accuracy of the compiled simulator against scipy's LSODA on the same equations.

For each controller, 25 seeded random gain sets within the default bounds are scored:

* ours: ``eha.sse_batch`` on the (25, 4) batch, single core, after a warm-up call, best of
  ``--repeats`` timed calls, in ms per 8 s run; taken five times, each right before a fifth of
  the lean loop's runs (below), and averaged, so that the target's ratio is of the same moments
  on a machine whose speed drifts;
* LSODA: ``scipy.integrate.solve_ivp(method="LSODA", rtol=1e-6, atol=1e-9)`` calling the same
  compiled right-hand side ``eha.closed_loop.closed_loop_rhs`` from Python, edge to edge of the
  square wave with ``t_eval`` at the samples;
* LSODA as above on the same equations run as plain Python (numba disabled), the same 25 gain
  sets (our kernels' own source, arrays and all, interpreted);
* the lean scipy loop (``benchmarks/lean_lsoda.py``): the closed loop as a scalar plain-Python
  right-hand side with ``math``, ``solve_ivp(method="LSODA", rtol=1e-6, atol=1e-9)`` edge to edge
  of the square wave, sharing no code with ``eha``: the baseline the 150x target is read
  against (DESIGN.md), and an independent check of the SSE;
* the largest relative SSE error of ours against the LSODA rtol-1e-10 reference.

Then the same comparison at the two tuned optima that dominate a grid's time (``--tuned``, on
by default): the gains PSO finds at (25 particles, 50 iterations), seed 0, in the paper's boxes.
The CSMC's sits on c1's upper bound with c2 = 0, so its sliding dynamics e'' + c1 e = const are
an undamped 50 Hz oscillator that the square wave's edges keep ringing for the whole run: every
method has to resolve it, and a run costs about six times a random gain set's.

It also reports the first-call time of a fresh subprocess (numba cache=True, so nothing is
recompiled once the cache is warm). Run: ``python benchmarks/bench_simulator.py [--method M]``
(ours with ``solver.method: M``: ``expm``, the default, ``auto`` with exact steps where the
loop is affine; ``auto``, DOP853 where the loop is not stiff; ``rodas``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import eha

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "eha"))
from reference_solution import lsoda_sse  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lean_lsoda import lean_sse  # noqa: E402

N_SETS = 25
#: The lean loop runs in this many blocks, each after a timing of ours (see :func:`bench`).
LEAN_BLOCKS = 5
SEED = 2024
#: Where the paper's grid spends its time: PSO's best gains at (25, 50), seed 0, default scenario
#: (``eha.optim.minimize(..., "pso", particles=25, iterations=50, rng=0)`` on ``eha.sse_batch``).
TUNED = {"msmc": [1000.0, 10000.0, 82022.25049669, 0.0],
         "csmc": [1e5, 0.0, 89303.2056, 80.0976507]}

_FRESH = """
import time, numpy as np
t0 = time.perf_counter()
import eha
t1 = time.perf_counter()
eha.sse_batch(eha.Scenario(), "msmc", np.array([[100.0, 1000.0, 1e4, 100.0]]))
t2 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f}")
"""


def gain_sets(controller: str, n: int = N_SETS, seed: int = SEED) -> np.ndarray:
    bounds = eha.make_controller(controller).bounds_array()
    rng = np.random.default_rng(seed)
    return bounds[:, 0] + rng.random((n, 4)) * (bounds[:, 1] - bounds[:, 0])


def bench(controller: str, scenario: eha.Scenario, repeats: int, py_func: bool,
          gains: np.ndarray | None = None) -> dict:
    gains = gain_sets(controller) if gains is None else gains
    n = gains.shape[0]
    result = eha.sse_batch(scenario, controller, gains)  # warm-up (and compilation if uncached)

    def ours_seconds() -> float:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            eha.sse_batch(scenario, controller, gains)
            times.append(time.perf_counter() - t0)
        return min(times)

    # The lean loop in blocks of gain sets, each right after a timing of ours: this machine's
    # speed drifts by tens of per cent within a minute, and the ratio is of the same moments.
    ours, lean, lean_s = [], [], 0.0
    for block in np.array_split(np.arange(n), min(n, LEAN_BLOCKS)):
        ours.append(ours_seconds())
        t0 = time.perf_counter()
        lean += [lean_sse(controller, g) for g in gains[block]]
        lean_s += time.perf_counter() - t0
    ours_ms = np.mean(ours) / n * 1e3
    lean_ms = lean_s / n * 1e3

    t0 = time.perf_counter()
    lsoda = [lsoda_sse(scenario, controller, g, rtol=1e-6, atol=1e-9) for g in gains]
    lsoda_ms = (time.perf_counter() - t0) / n * 1e3
    nfev = np.mean([e for _, e in lsoda])

    reference = np.array([lsoda_sse(scenario, controller, g)[0] for g in gains])
    err = np.abs(result.sse / reference - 1.0)
    lsoda_err = np.abs(np.array([s for s, _ in lsoda]) / reference - 1.0)
    lean_err = np.abs(np.array([s for s, _ in lean]) / reference - 1.0)
    out = dict(ours_ms=ours_ms, lsoda_ms=lsoda_ms, ratio=lsoda_ms / ours_ms,
               lean_ms=lean_ms, ratio_lean=lean_ms / ours_ms, lean_nfev=np.mean([e for _, e in lean]),
               lean_err=lean_err.max(),
               steps=result.n_steps.mean(), max_steps=result.n_steps.max(), nfev=nfev,
               err=err.max(), lsoda_err=lsoda_err.max(), n_bad=int(result.diverged.sum()))
    if py_func:
        out["lsoda_py_ms"] = _lsoda_plain_python_ms(controller, gains)
        out["ratio_py"] = out["lsoda_py_ms"] / ours_ms
    return out


_PLAIN = """
import sys, time, numpy as np
sys.path.insert(0, {tests!r})
import eha
from reference_solution import lsoda_sse
gains = np.array({gains!r})
t0 = time.perf_counter()
for g in gains:
    lsoda_sse(eha.Scenario(), {controller!r}, g, rtol=1e-6, atol=1e-9)
print((time.perf_counter() - t0) / len(gains) * 1e3)
"""


def _lsoda_plain_python_ms(controller: str, gains: np.ndarray) -> float:
    """LSODA on the same equations run as plain Python (numba disabled), ms per run."""
    tests = str(Path(__file__).resolve().parents[1] / "tests" / "eha")
    code = _PLAIN.format(tests=tests, gains=gains.tolist(), controller=controller)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    return float(out.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--no-tuned", dest="tuned", action="store_false",
                        help="skip the comparison at the tuned optima (about 5 s)")
    parser.add_argument("--no-plain-python", dest="py_func", action="store_false",
                        help="skip the LSODA baseline with the equations as plain Python (about 4 s per controller)")
    parser.add_argument("--method", choices=eha.scenario.METHODS, default=eha.SolverSettings.method,
                        help=f"solver.method of ours (default {eha.SolverSettings.method}, the simulator's)")
    args = parser.parse_args()

    scenario = eha.Scenario(solver=eha.SolverSettings(method=args.method))
    s = scenario.solver
    print(f"scenario: default (10500 N load, 8 s at 1 ms); solver method={s.method} rtol={s.rtol:g} atol={s.atol}"
          + (f" explicit_rtol={s.explicit_rtol:g}" if s.method == "auto" else ""))
    print(f"{N_SETS} random gain sets per controller (seed {SEED}), best of {args.repeats} timed batch calls\n")
    header = (f"{'ctrl':5} {'ours ms/run':>11} {'LSODA ms/run':>12} {'ratio':>7} {'steps':>6} "
              f"{'max st':>7} {'LSODA nfev':>10} {'max rel err':>11} {'LSODA 1e-6 err':>14} {'diverged':>8}")
    print(header)
    for controller in ("msmc", "csmc"):
        r = bench(controller, scenario, args.repeats, args.py_func)
        print(f"{controller:5} {r['ours_ms']:11.3f} {r['lsoda_ms']:12.1f} {r['ratio']:7.1f} {r['steps']:6.0f} "
              f"{r['max_steps']:7d} {r['nfev']:10.0f} {r['err']:11.2e} {r['lsoda_err']:14.2e} {r['n_bad']:8d}")
        print(f"      lean scipy loop (scalar plain-Python RHS, LSODA rtol 1e-6): {r['lean_ms']:.0f} ms/run, "
              f"{r['lean_nfev']:.0f} RHS calls, max rel err {r['lean_err']:.1e}; ratio {r['ratio_lean']:.0f} "
              f"(target >= 150)")
        if "lsoda_py_ms" in r:
            print(f"      LSODA with our kernels' source as plain Python (numba disabled): "
                  f"{r['lsoda_py_ms']:.0f} ms/run, ratio {r['ratio_py']:.0f}")

    if args.tuned:
        print("\nat the tuned optima (PSO, 25 x 50, seed 0), the runs a grid spends its time on:")
        for controller, gains in TUNED.items():
            r = bench(controller, scenario, args.repeats, False, np.array([gains]))
            print(f"{controller:5} ours {r['ours_ms']:.2f} ms/run, {r['steps']:.0f} steps, rel err {r['err']:.1e}; "
                  f"lean scipy loop {r['lean_ms']:.0f} ms/run, {r['lean_nfev']:.0f} RHS calls, rel err "
                  f"{r['lean_err']:.1e}; ratio {r['ratio_lean']:.0f}")

    fresh = subprocess.run([sys.executable, "-c", _FRESH], capture_output=True, text=True, check=True)
    t_import, t_first = (float(v) for v in fresh.stdout.split())
    print(f"\nfresh process (numba cache): import eha {t_import:.2f} s, first sse_batch call {t_first:.2f} s")


if __name__ == "__main__":
    main()
