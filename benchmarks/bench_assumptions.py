"""Cost of the assumption axes: sampled-data control against the continuous loop, and a run
in an ensemble batch against a single-plant batch, on the same gain sets in the same run.

* For each controller, 25 seeded random gain sets in the paper's default box and 25 in the
  fair preset's box (conf/controller/*_fair.yaml: Q and K within what 1 kHz realises), scored
  by ``eha.sse_batch`` continuous and with ``sample_time`` 1 ms and 0.5 ms: ms per 8 s run,
  best of ``--repeats`` timed calls after a warm-up, and the median steps per run.
* ``eha.sse_ensemble`` of the same 25 gain sets on 8 plants (+-20 %, 0-15 kN) in one call,
  against ``eha.sse_batch`` of them on the nominal plant and of the same 8 x 25 runs plant by
  plant: ms per (gain set, plant) run.

Run: ``python benchmarks/bench_assumptions.py``. Single core; the machine's other load shows
in the numbers, which is why every comparison is measured side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

import eha

N_SETS = 25
SEED = 2024
FAIR_BOXES = {
    "msmc": {"c1": (0.0, 1e5), "c2": (0.0, 1e7), "Q": (1.0, 2000.0), "K": (1.0, 2000.0)},
    "csmc": {"c1": (0.0, 3e6), "c2": (0.0, 1e4), "Q": (1.0, 2000.0), "K": (1.0, 2000.0)},
}


def _gains(bounds: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(SEED)
    return bounds[:, 0] + rng.random((N_SETS, 4)) * (bounds[:, 1] - bounds[:, 0])


def _best_ms(call, repeats: int, runs: int) -> float:
    call()  # warm-up (compilation if the cache is cold)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    scenario = eha.Scenario()
    print(f"{N_SETS} random gain sets per controller and box (seed {SEED}); best of {args.repeats}; "
          f"ms per 8 s run (median steps)\n")
    print(f"{'ctrl':5} {'box':8} {'continuous':>16} {'Tc = 1 ms':>16} {'Tc = 0.5 ms':>16} {'1 ms / cont.':>12}")
    for name in ("msmc", "csmc"):
        for box_name, box in (("paper", None), ("fair", FAIR_BOXES[name])):
            base = eha.CONTROLLERS[name]() if box is None else eha.CONTROLLERS[name](bounds=box)
            gains = _gains(base.bounds_array())
            cells = []
            for tc in (None, 1e-3, 5e-4):
                ctrl = eha.CONTROLLERS[name](bounds=base.bounds, sample_time=tc)
                ms = _best_ms(lambda: eha.sse_batch(scenario, ctrl, gains), args.repeats, N_SETS)
                steps = float(np.median(eha.sse_batch(scenario, ctrl, gains).n_steps))
                cells.append((ms, steps))
            print(f"{name:5} {box_name:8} " + " ".join(f"{ms:8.2f} ({st:5.0f})" for ms, st in cells)
                  + f" {cells[1][0] / cells[0][0]:12.2f}")

    members = eha.PlantEnsemble(n_plants=8, spread={p: 0.2 for p in eha.UNCERTAIN_PARAMETERS},
                                load=(0.0, 15000.0), seed=1).draw(scenario.plant, scenario.disturbance)
    print(f"\nensemble batch ({N_SETS} gain sets x {len(members)} plants) against a single-plant batch, "
          f"ms per run")
    for name in ("msmc", "csmc"):
        for tc in (None, 1e-3):
            ctrl = eha.CONTROLLERS[name](sample_time=tc)
            gains = _gains(ctrl.bounds_array() if tc is None else
                           eha.CONTROLLERS[name](bounds=FAIR_BOXES[name]).bounds_array())
            single = _best_ms(lambda: eha.sse_batch(scenario, ctrl, gains), args.repeats, N_SETS)
            batch = _best_ms(lambda: eha.sse_ensemble(scenario, ctrl, gains, members), args.repeats,
                             N_SETS * len(members))
            # the same runs, one single-plant call per member (the batch saves these calls)
            scenarios = [dataclasses.replace(scenario, plant=p, disturbance=float(f), model_plant=scenario.plant)
                         for p, f in zip(members.plants, members.loads)]
            looped = _best_ms(lambda: [eha.sse_batch(sc, ctrl, gains) for sc in scenarios], args.repeats,
                              N_SETS * len(members))
            label = "continuous" if tc is None else "Tc = 1 ms, fair box"
            print(f"{name:5} {label:20} nominal plant {single:7.2f}   per plant in the batch {batch:7.2f}"
                  f"   the same runs plant by plant {looped:7.2f}")


if __name__ == "__main__":
    main()
