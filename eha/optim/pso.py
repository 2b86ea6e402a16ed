"""Inertia-weight particle swarm optimisation (Shi and Eberhart, 1998).

``v = w(t) v + c1 r1 (pbest - x) + c2 r2 (gbest - x)``, ``|v_d| <= vmax_d``,
``x += v``, positions clipped to the bounds, with ``w`` falling linearly from
``w_start`` to ``w_end`` over the run.
"""

from __future__ import annotations

import numpy as np

from ._common import FloatArray, OptionSpec, Swarm

OPTIONS: dict[str, dict[str, OptionSpec]] = {
    "paper": {
        "w_start": OptionSpec(0.9),
        "w_end": OptionSpec(0.4),
        "c1": OptionSpec(2.0),
        "c2": OptionSpec(2.0),
        "velocity_clamp": OptionSpec(
            0.2, lambda v: v > 0, "a number > 0 (fraction of the range) or None", allow_none=True
        ),
    },
}
# There is no single authors' code for inertia-weight PSO, so the reference
# variant is the paper's algorithm unchanged.
OPTIONS["reference_code"] = dict(OPTIONS["paper"])


def inertia_weight(t: int, iterations: int, w_start: float, w_end: float) -> float:
    """Inertia weight of the move made after iteration ``t``'s evaluation.

    ``w(t) = w_start - (w_start - w_end) t / T`` for ``t = 1..T``, the usual
    linear schedule (``w = wMax - l (wMax - wMin)/Max_iter``), which reaches
    ``w_end`` at ``t = T``.

    Parameters
    ----------
    t
        1-based iteration number.
    iterations
        Total iterations T.
    w_start, w_end
        Weights at ``t = 0`` and ``t = T``.
    """
    return w_start - (w_start - w_end) * t / iterations


class PSO(Swarm):
    """Inertia-weight PSO with velocity clamp and clipped positions.

    Both variants are identical (no authors' code to differ from).

    Random draws, in order: initial positions ``rng.random((n, d))``; then,
    for each move, ``r1 = rng.random((n, d))`` and ``r2 = rng.random((n, d))``.
    Velocities start at 0.
    """

    def setup(self) -> None:
        clamp = self.opt["velocity_clamp"]
        self.vmax = None if clamp is None else clamp * (self.high - self.low)
        self.v = np.zeros((self.n, self.low.size))
        self.pbest: FloatArray | None = None
        self.pbest_cost: FloatArray | None = None

    def move(
        self, t: int, x: FloatArray, costs: FloatArray, best_x: FloatArray, best_cost: float
    ) -> FloatArray:
        if self.pbest is None or self.pbest_cost is None:
            self.pbest, self.pbest_cost = x.copy(), costs.copy()
        else:
            better = costs < self.pbest_cost
            self.pbest[better] = x[better]
            self.pbest_cost[better] = costs[better]
        o = self.opt
        w = inertia_weight(t, self.iterations, o["w_start"], o["w_end"])  # type: ignore[arg-type]
        r1 = self.rng.random(x.shape)
        r2 = self.rng.random(x.shape)
        v = w * self.v + o["c1"] * r1 * (self.pbest - x) + o["c2"] * r2 * (best_x - x)
        if self.vmax is not None:
            v = np.clip(v, -self.vmax, self.vmax)
        self.v = v
        return np.clip(x + v, self.low, self.high)
