"""Differential evolution: :func:`scipy.optimize.differential_evolution`, wrapped.

The library runs the algorithm; this module only maps the shared interface onto it so
that a run spends the same budget as PSO, GSA and PSO-GSA, ``particles x iterations``
evaluations, one batch call per iteration:

- **population = particles.** scipy's population is ``popsize * d`` members unless
  ``init`` is an array; ``init`` here is an array of exactly ``particles`` points, a Latin
  hypercube (:class:`scipy.stats.qmc.LatinHypercube`, scipy's own default initialisation)
  drawn from the run's Generator, so ``popsize`` is unused (a 25-particle run at d = 4 is
  ``popsize = 6.25``, which ``popsize`` cannot express). scipy needs at least 5 members
  (its mutation strategies draw up to 4 others), so ``particles >= 5``.
- **one batch per generation.** ``vectorized=True`` (which needs, and gets,
  ``updating='deferred'``): the objective sees the whole population of trial vectors in
  one call. The initial population costs one call, so ``maxiter = iterations - 1``
  generations follow it.
- **nothing outside the budget.** ``polish=False`` (scipy's default polishes the best point
  with L-BFGS-B, evaluations beyond the budget). scipy counts a vectorized call as *one*
  evaluation in its own ``nfev``; :class:`~eha.optim.OptimResult` counts points,
  ``particles`` per call.
- **scipy's own defaults otherwise**: strategy ``best1bin``, mutation dithered in
  ``U(0.5, 1)`` per generation, recombination 0.7, out-of-bounds trial coordinates redrawn
  uniformly inside the box, its random draws from the run's Generator (``rng=``).

Where the budget can differ (stated, and counted in ``nfev`` / ``nit``):

- scipy stops when ``std(costs) <= atol + tol * |mean(costs)|`` over the population
  (any infinite cost: never). scipy's default ``tol = 0.01`` would end runs early whenever
  the costs agree within 1 %; the defaults here are ``tol = atol = 0``, so a run stops early
  only when all ``particles`` costs are finite and exactly equal (a constant objective, or a
  population collapsed onto one point, where further generations could not move). Set
  ``algo.options.tol=0.01`` for scipy's default rule; ``nit < iterations`` then says it fired.
- when every cost of the population is ``+inf`` (all diverged), scipy evaluates the same
  population again at the start of the next generation, before the trial vectors: that
  repeat is one call of the budget like any other. The wrapper never lets scipy make more
  than ``iterations`` calls.

Both variants are identical (there is no paper or authors' code to differ from).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._common import FloatArray, IterationState, OptimResult, OptionSpec, Tracker, evaluate

#: Fewest particles scipy accepts in an initial population array.
MIN_PARTICLES = 5
MIN_PARTICLES_WHY = "scipy's differential_evolution needs a population of at least 5"
#: scipy's fixed choices (not numbers, so not options).
STRATEGY = "best1bin"

OPTIONS: dict[str, dict[str, OptionSpec]] = {
    "paper": {
        "mutation_min": OptionSpec(0.5, lambda v: 0 <= v < 2, "a number in [0, 2)"),
        "mutation_max": OptionSpec(1.0, lambda v: 0 <= v < 2, "a number in [0, 2)"),
        "recombination": OptionSpec(0.7, lambda v: 0 <= v <= 1, "a number in [0, 1]"),
        "tol": OptionSpec(0.0, lambda v: v >= 0, "a number >= 0"),
        "atol": OptionSpec(0.0, lambda v: v >= 0, "a number >= 0"),
    },
}
OPTIONS["reference_code"] = dict(OPTIONS["paper"])


class _Escape(Exception):
    """Carries an exception (or a stop) of the objective wrapper out of scipy unchanged:
    scipy turns a ValueError or TypeError of the objective into a RuntimeError."""

    def __init__(self, error: BaseException | None = None) -> None:
        super().__init__()
        self.error = error


def initial_population(rng: np.random.Generator, low: FloatArray, high: FloatArray, n: int) -> FloatArray:
    """``n`` Latin-hypercube points in the box (scipy's ``qmc``, which spawns its own child
    Generator from ``rng``), clipped so float rounding cannot leave it."""
    from scipy.stats import qmc  # here: it takes 1 s to import, and most runs do not use it

    unit = qmc.LatinHypercube(low.size, rng=rng).random(n)
    return np.clip(qmc.scale(unit, low, high), low, high)


def solve(
    fun: Callable[[FloatArray], ArrayLike],
    low: FloatArray,
    high: FloatArray,
    particles: int,
    iterations: int,
    rng: np.random.Generator,
    variant: str,
    options: dict[str, float | None],
    *,
    algo: str,
    callback: Callable[[IterationState], object] | None,
    record_population: bool,
) -> OptimResult:
    """Run scipy's differential evolution within the budget (see the module docstring)."""
    o: dict[str, Any] = options
    if o["mutation_min"] > o["mutation_max"]:
        raise ValueError(f"option mutation_min ({o['mutation_min']}) must be <= mutation_max "
                         f"({o['mutation_max']})")
    tracker = Tracker(iterations, callback, record_population)
    previous: list[tuple[FloatArray, FloatArray]] = []  # the last call's positions and costs
    repeats = 0

    def batch(xt: FloatArray) -> FloatArray:
        nonlocal repeats
        if tracker.nit >= iterations:
            raise _Escape()  # a call beyond the budget (the all-inf repeat): not evaluated
        # scipy sends (d, S); its unit-cube rescaling may round an ulp past a bound
        x = np.clip(np.asarray(xt, dtype=float).T, low, high)
        if previous and np.all(np.isinf(previous[0][1])) and np.array_equal(x, previous[0][0]):
            repeats += 1
        try:
            costs = evaluate(fun, x)
            stop = tracker.observe(x, costs)
        except Exception as exc:  # noqa: BLE001 - re-raised unchanged outside scipy
            raise _Escape(exc) from None
        previous[:] = [(x, costs)]
        if stop:
            raise _Escape()
        return costs

    from scipy.optimize import differential_evolution

    converged = False
    try:
        differential_evolution(
            batch, np.column_stack([low, high]), strategy=STRATEGY, maxiter=iterations - 1,
            init=initial_population(rng, low, high, particles),
            mutation=(o["mutation_min"], o["mutation_max"]), recombination=o["recombination"],
            tol=o["tol"], atol=o["atol"], polish=False, vectorized=True, updating="deferred",
            rng=rng,
        )
        # scipy returned before the budget was spent: only its convergence test ends a run
        # early (it gets no callback and no maxfun)
        converged = tracker.nit < iterations
    except _Escape as esc:
        if esc.error is not None:
            raise esc.error from None
    res = tracker.result(algo=algo, variant=variant, options=options)
    if converged:
        res.message = (f"converged at iteration {tracker.nit} of {iterations}: std of the population's costs "
                       f"<= atol + tol |mean| (atol={o['atol']:g}, tol={o['tol']:g}) ({algo}, variant {variant})")
    if repeats:
        res.message += (f"; {repeats} iteration(s) re-evaluated an all-diverged population "
                        "(scipy recomputes a population whose costs are all +inf)")
    return res
