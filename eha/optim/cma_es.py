"""CMA-ES (Hansen's covariance matrix adaptation evolution strategy) from the ``cmaes``
package, wrapped.

``cmaes.CMA`` (CyberAgent AI Lab's ``cmaes``, the CMA-ES behind Optuna's sampler) runs the
algorithm through its ask-and-tell interface; this module only drives it within the
shared budget:

- **population = particles**: ``population_size=particles``, so each iteration asks for and
  evaluates ``particles`` points in one batch, then tells the library their costs; a run
  makes exactly ``particles x iterations`` evaluations. The package's rank-mu learning rate
  is 0 (a division by zero in its weights) below 4 points, its smallest default population,
  so ``particles >= 4``.
- **the box normalised to [0, 1]^d**: the strategy runs on ``z = (x - low) / (high - low)``,
  so one step size fits every gain whatever its units; the objective sees
  ``x = low + z (high - low)`` (clipped against float rounding).
- **initial mean and step size**: the centre of the box, ``sigma0 = 0.25`` of each range by
  default (``algo.options.sigma0``), so that mean +- 2 sigma0 spans the box, as Hansen's
  tutorial advises for an optimum expected anywhere in it.
- **bounds the package's way**: ``bounds=[[0, 1]] * d``; ``ask()`` resamples a point up to
  100 times (``n_max_resampling``) until it is inside the box, then clips the last sample.
- **seeded from the Generator**: the package draws from its own
  ``numpy.random.RandomState(seed)``, seeded by one integer drawn from the run's Generator
  (no global random state).
- **no restarts, no stopping rule**: the package's ``should_stop()`` is not consulted; the
  run uses its whole budget. ``+inf`` costs (diverged runs) rank last.

Both variants are identical (there is no paper or authors' code to differ from).
"""

from __future__ import annotations

import numpy as np

from ._common import FloatArray, OptionSpec, Swarm

#: Fewest particles the package's weights are defined for.
MIN_PARTICLES = 4
MIN_PARTICLES_WHY = "the cmaes package's recombination weights need a population of at least 4"

OPTIONS: dict[str, dict[str, OptionSpec]] = {
    "paper": {
        "sigma0": OptionSpec(0.25, lambda v: 0 < v <= 1, "a number in (0, 1] (fraction of each range)"),
    },
}
OPTIONS["reference_code"] = dict(OPTIONS["paper"])


class CMAES(Swarm):
    """``cmaes.CMA`` on the normalised box; each ``move`` tells the evaluated population and
    asks for the next.

    Random draws: one ``rng.integers(2**32)`` seeds the package's RandomState; every other
    draw is the package's.
    """

    def setup(self) -> None:
        from cmaes import CMA  # here: it imports scipy.stats, 1 s, which most runs do not use

        d = self.low.size
        self.width = self.high - self.low
        self.cma = CMA(mean=np.full(d, 0.5), sigma=float(self.opt["sigma0"]),  # type: ignore[arg-type]
                       bounds=np.tile([0.0, 1.0], (d, 1)), seed=int(self.rng.integers(2**32)),
                       population_size=self.n)
        self.z: FloatArray | None = None

    def _ask(self) -> FloatArray:
        self.z = np.array([self.cma.ask() for _ in range(self.n)])
        return np.clip(self.low + self.z * self.width, self.low, self.high)

    def initial_positions(self) -> FloatArray:
        return self._ask()

    def move(
        self, t: int, x: FloatArray, costs: FloatArray, best_x: FloatArray, best_cost: float
    ) -> FloatArray:
        assert self.z is not None
        self.cma.tell([(z, float(c)) for z, c in zip(self.z, costs, strict=True)])
        return self._ask()
