"""Uniform random search: a fresh Latin hypercube of ``particles`` points per iteration.

Each iteration draws ``particles`` points with :class:`scipy.stats.qmc.LatinHypercube`
(one engine per run, seeded from the run's Generator: scipy spawns its own child Generator
from it), scaled to the box; nothing is learnt from earlier iterations, so the best-so-far
of ``particles x iterations`` evaluations is the baseline every optimiser should beat at
that budget. The Latin hypercube stratifies each coordinate within an iteration (every
one of the ``particles`` slices of each range holds one point), which random points
uniform in the box do not.

There are no constants (no options); both variants are identical.
"""

from __future__ import annotations

import numpy as np

from ._common import FloatArray, OptionSpec, Swarm

OPTIONS: dict[str, dict[str, OptionSpec]] = {"paper": {}, "reference_code": {}}


class RandomSearch(Swarm):
    """Latin-hypercube samples of the box, independent from one iteration to the next."""

    def setup(self) -> None:
        from scipy.stats import qmc  # here: it takes 1 s to import, and most runs do not use it

        self.engine = qmc.LatinHypercube(self.low.size, rng=self.rng)

    def _sample(self) -> FloatArray:
        from scipy.stats import qmc

        return np.clip(qmc.scale(self.engine.random(self.n), self.low, self.high), self.low, self.high)

    def initial_positions(self) -> FloatArray:
        return self._sample()

    def move(
        self, t: int, x: FloatArray, costs: FloatArray, best_x: FloatArray, best_cost: float
    ) -> FloatArray:
        return self._sample()
