"""Hybrid PSO-GSA (Mirjalili and Mohd Hashim, 2010).

S. Mirjalili, S. Z. Mohd Hashim, "A New Hybrid PSOGSA Algorithm for Function
Optimization", ICCIA 2010, pp. 374-377: GSA accelerations ``a_i`` (gravity
between all agents, eqs. (1)-(8) of the hybrid paper, ``G0 = 1``,
``alpha = 20``), then

``v_i = w v_i + c1' rand a_i + c2' rand (gbest - x_i)``, ``x_i += v_i``

with ``c1' = 0.5``, ``c2' = 1.5`` and ``gbest`` the best position so far. The
paper leaves ``w`` open; the authors' code draws it uniformly per agent and
dimension, and so do both variants here.
"""

from __future__ import annotations

import math

import numpy as np

from ._common import MATLAB_EPS, FloatArray, OptionSpec, PairwiseSwarm, gsa_masses
from .gsa import gsa_acceleration

_POSITIVE = (lambda v: v > 0, "a number > 0")
OPTIONS: dict[str, dict[str, OptionSpec]] = {
    "paper": {
        "G0": OptionSpec(1.0),
        "alpha": OptionSpec(20.0),
        "c1": OptionSpec(0.5),
        "c2": OptionSpec(1.5),
        "eps": OptionSpec(MATLAB_EPS, *_POSITIVE),
    },
    "reference_code": {
        "G0": OptionSpec(1.0),
        "alpha": OptionSpec(23.0),
        "c1": OptionSpec(0.5),
        "c2": OptionSpec(1.5),
        "initial_velocity_scale": OptionSpec(0.3, lambda v: v >= 0, "a number >= 0"),
        "mass_offset": OptionSpec(0.99),
        "mass_scale": OptionSpec(5.0, *_POSITIVE),
    },
}


def gravitational_constant(
    t: int, iterations: int, G0: float, alpha: float, variant: str = "paper"
) -> float:
    """PSO-GSA's gravitational constant at 1-based iteration ``t``.

    ``paper``: ``G0 exp(-alpha t / T)``; ``reference_code``:
    ``G0 exp(-alpha (t - 1) / T)`` (the code's ``G = exp(-23 (iteration-1)/T)``).
    """
    step = t - 1 if variant == "reference_code" else t
    return G0 * math.exp(-alpha * step / iterations)


def reference_masses(costs: FloatArray, offset: float, scale: float) -> FloatArray:
    """Masses of the PSOGSA source code v3.0.

    ``m_i = (f_i - offset * worst)/(best - worst)``, then normalised in place
    one agent after another, ``m_i = scale m_i / sum(m)`` with the sum taken
    anew at each step (so it includes the already-normalised masses). The
    result may be negative: that is the code's behaviour.

    ``worst``/``best`` are over the finite costs and infinite-cost agents get
    mass 0; if all finite costs are equal (the code divides 0 by 0), or all
    are infinite, the (finite) agents share ``scale`` equally. A step whose
    running sum is 0 yields mass 0 instead of the code's inf/NaN.
    """
    finite = np.isfinite(costs)
    n_finite = int(finite.sum())
    if n_finite == 0:
        return np.full(costs.shape, scale / costs.size)
    fin = costs[finite]
    best, worst = float(fin.min()), float(fin.max())
    m = np.zeros_like(costs)
    if best == worst:
        m[finite] = scale / n_finite
        return m
    m[finite] = (fin * 0.5 - offset * worst * 0.5) / (best * 0.5 - worst * 0.5)
    # A scalar recurrence over agents (the running sum S_{i+1} = S_i - m_i + m_i'),
    # O(n), and it is what the code computes.
    vals = m.tolist()
    total = math.fsum(vals)
    for i, mi in enumerate(vals):
        new = scale * mi / total if total != 0.0 and math.isfinite(total) else 0.0
        total += new - mi
        vals[i] = new if math.isfinite(new) else 0.0
    return np.asarray(vals)


def reference_acceleration(
    x: FloatArray,
    masses: FloatArray,
    G: float,
    pair_rand: FloatArray,
    work: FloatArray | None = None,
) -> FloatArray:
    """Acceleration of the PSOGSA code: per dimension, sign of the separation.

    ``force_id = sum_k rand_ikd G m_k m_i sign(x_kd - x_id)`` and
    ``a_id = force_id / m_i`` (0 where ``m_i = 0``, where the code gives NaN).

    Parameters
    ----------
    x
        Positions, shape (n, d).
    masses
        Masses from :func:`reference_masses`, shape (n,).
    G
        Gravitational constant.
    pair_rand
        Uniform draws, shape (n, n, d); ``[i, k, d]`` weights ``k``'s pull on ``i``.
    work
        Optional (n, n, d) scratch array (avoids a large allocation per call).
    """
    sign = np.subtract(x[None, :, :], x[:, None, :], out=work)
    np.sign(sign, out=sign)  # [i, k, d] = sign(x_kd - x_id)
    pull = np.einsum("ikd,k,ikd->id", pair_rand, masses, sign)
    force = G * masses[:, None] * pull
    safe = np.where(masses == 0.0, 1.0, masses)[:, None]
    return np.where(masses[:, None] == 0.0, 0.0, force / safe)


class PSOGSA(PairwiseSwarm):
    """PSO-GSA hybrid.

    Variants
    --------
    ``paper``
        Velocities start at 0; GSA masses (eqs. 7-8 of the hybrid paper) and
        accelerations from all agents (no Kbest in the hybrid) with a
        ``rand_j`` per pair and dimension (as for GSA) and Euclidean
        ``R_ij + eps``;
        ``G = G0 exp(-alpha t/T)``; positions clipped to the bounds.
    ``reference_code``
        Mirjalili's "PSOGSA source code v3.0": velocities start at
        ``0.3 N(0, 1)``; masses from :func:`reference_masses`;
        ``G = G0 exp(-23 (t-1)/T)``; sign-of-separation forces
        (:func:`reference_acceleration`); positions clipped before each
        evaluation (the same evaluated positions as clipping after the move).

    In both, ``w``, and the two ``rand`` of the velocity update are fresh
    uniform draws per agent and dimension.

    Random draws, in order: initial positions ``rng.random((n, d))``
    (``reference_code``: then ``rng.standard_normal((n, d))`` for the initial
    velocities); per move, the force draws ``rng.random((n, n, d))``, then
    ``w``, ``rand`` for the acceleration term and ``rand`` for the gbest term,
    each ``rng.random((n, d))``.
    """

    def initial_positions(self) -> FloatArray:
        x = super().initial_positions()
        if self.code:
            scale = float(self.opt["initial_velocity_scale"])  # type: ignore[arg-type]
            self.v = scale * self.rng.standard_normal(x.shape)
        return x

    def move(
        self, t: int, x: FloatArray, costs: FloatArray, best_x: FloatArray, best_cost: float
    ) -> FloatArray:
        o = self.opt
        n, d = x.shape
        G = gravitational_constant(t, self.iterations, o["G0"], o["alpha"], self.variant)  # type: ignore[arg-type]
        if self.code:
            masses = reference_masses(costs, o["mass_offset"], o["mass_scale"])  # type: ignore[arg-type]
            pair_rand = self.rng.random(out=self._rand)
            a = reference_acceleration(x, masses, G, pair_rand, self._work)
        else:
            masses = gsa_masses(costs)
            pair_rand = self.rng.random(out=self._rand)
            a = gsa_acceleration(x, masses, n, G, o["eps"], pair_rand, self._work)  # type: ignore[arg-type]
        w = self.rng.random((n, d))
        r1 = self.rng.random((n, d))
        r2 = self.rng.random((n, d))
        self.v = w * self.v + o["c1"] * r1 * a + o["c2"] * r2 * (best_x - x)
        return np.clip(x + self.v, self.low, self.high)
