"""Gravitational search algorithm (Rashedi, Nezamabadi-pour and Saryazdi, 2009).

E. Rashedi, H. Nezamabadi-pour, S. Saryazdi, "GSA: A Gravitational Search
Algorithm", Information Sciences 179 (2009) 2232-2248:

- ``G(t) = G0 exp(-alpha t / T)``, eq. (28), for iterations ``t = 1..T``;
- ``m_i = (fit_i - worst)/(best - worst)``, ``M_i = m_i / sum m``, eqs. (14)-(16);
- ``a_i^d = sum_{j in Kbest, j != i} rand_j G M_j (x_j^d - x_i^d)/(R_ij + eps)``,
  eqs. (7)-(10) and (21), the passive mass of ``i`` cancelling its inertial
  mass; ``R_ij`` is the Euclidean distance;
- ``v_i^d = rand_i v_i^d + a_i^d``, ``x_i^d += v_i^d``, eqs. (11)-(12).
"""

from __future__ import annotations

import math

import numpy as np

from ._common import MATLAB_EPS, FloatArray, OptionSpec, PairwiseSwarm, gsa_masses, kbest_count

_COMMON = {
    "G0": OptionSpec(100.0),
    "alpha": OptionSpec(20.0),
    "final_kbest_fraction": OptionSpec(0.02, lambda f: 0.0 < f <= 1.0, "a number in (0, 1]"),
    "eps": OptionSpec(MATLAB_EPS, lambda e: e > 0, "a number > 0"),
}
OPTIONS: dict[str, dict[str, OptionSpec]] = {"paper": dict(_COMMON), "reference_code": dict(_COMMON)}


def gravitational_constant(t: int, iterations: int, G0: float, alpha: float) -> float:
    """``G(t) = G0 exp(-alpha t / T)`` (eq. 28; ``Gconstant.m`` of the code v1.1)."""
    return G0 * math.exp(-alpha * t / iterations)


def gsa_acceleration(
    x: FloatArray,
    masses: FloatArray,
    kbest: int,
    G: float,
    eps: float,
    pair_rand: FloatArray,
    work: FloatArray | None = None,
) -> FloatArray:
    """GSA accelerations of all agents, vectorised over agent pairs.

    Parameters
    ----------
    x
        Positions, shape (n, d).
    masses
        Normalised masses, shape (n,).
    kbest
        Number of heaviest agents that attract (ties broken by index, like
        MATLAB's stable ``sort(M, 'descend')``).
    G
        Gravitational constant of this iteration.
    eps
        Softening added to the distance.
    pair_rand
        Uniform draws, shape (n, n, d) (one per pair and dimension) or (n, n)
        (one per pair); entry ``[i, j]`` weights the pull of ``j`` on ``i``.
    work
        Optional scratch array of shape (n, n, d) for the pairwise separations;
        reusing one avoids a fresh large allocation (and its page faults),
        which dominates the cost for 50 agents.

    Returns
    -------
    ndarray, shape (n, d)
    """
    n = x.shape[0]
    order = np.argsort(-masses, kind="stable")
    attract = np.zeros(n)
    attract[order[:kbest]] = masses[order[:kbest]]
    diff = np.subtract(x[None, :, :], x[:, None, :], out=work)  # diff[i, j] = x_j - x_i
    dist = np.sqrt(np.einsum("ijd,ijd->ij", diff, diff))
    # j == i contributes nothing (diff is 0), so the paper's j != i needs no mask.
    weight = attract[None, :] / (dist + eps)
    if pair_rand.ndim == 2:
        return G * np.einsum("ij,ijd->id", pair_rand * weight, diff)
    return G * np.einsum("ijd,ij,ijd->id", pair_rand, weight, diff)


class GSA(PairwiseSwarm):
    """GSA with Kbest elitism.

    Variants
    --------
    ``paper``
        Positions clipped to the bounds (the paper does not say how bounds
        are kept).
    ``reference_code``
        As Rashedi's MATLAB code v1.1 (``space_bound.m``): a coordinate that
        left its range is re-drawn uniformly in it; velocities are kept.

    In both, ``rand_j`` (eq. 7) and ``rand_i`` (eq. 11) are fresh draws per
    pair and dimension and per agent and dimension, as in the code. (Read as
    one scalar per pair and per agent, the update is rotation invariant and
    the swarm stalls far from the optimum -- sphere ~1e2 after 1000
    iterations instead of the paper's ~1e-11 -- so the paper's own results
    imply the per-dimension reading.) Kbest never falls below one agent (the
    code's rounding reaches 0 for fewer than 25 agents at the last
    iteration, switching gravity off).

    Random draws, in order: initial positions ``rng.random((n, d))``; per
    move, the force draws ``rng.random((n, n, d))``, the velocity draws
    ``rng.random((n, d))``, and for ``reference_code`` a ``rng.random((n, d))``
    re-draw array used where a coordinate left the box. Velocities start at 0.
    """

    def move(
        self, t: int, x: FloatArray, costs: FloatArray, best_x: FloatArray, best_cost: float
    ) -> FloatArray:
        o = self.opt
        n, d = x.shape
        G = gravitational_constant(t, self.iterations, o["G0"], o["alpha"])  # type: ignore[arg-type]
        k = kbest_count(t, self.iterations, n, o["final_kbest_fraction"])  # type: ignore[arg-type]
        masses = gsa_masses(costs)
        pair_rand = self.rng.random(out=self._rand)
        a = gsa_acceleration(x, masses, k, G, o["eps"], pair_rand, self._work)  # type: ignore[arg-type]
        self.v = self.rng.random((n, d)) * self.v + a
        new = x + self.v
        if self.code:
            redraw = self.low + self.rng.random((n, d)) * (self.high - self.low)
            out = (new > self.high) | (new < self.low)
            new = np.where(out, redraw, new)
        # Clip in both variants: it is the paper variant's rule, and for the
        # re-draw it only guards against float rounding at the upper bound.
        return np.clip(new, self.low, self.high)
