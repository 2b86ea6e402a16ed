"""The tuning objective over an ensemble of plants: nominal, mean, worst case or CVaR."""

from __future__ import annotations

import math

import numpy as np


def aggregate(costs: np.ndarray, objective: str, level: float = 0.9) -> np.ndarray:
    """One cost per gain set from its SSEs on every plant.

    Parameters
    ----------
    costs : ndarray, shape (n, n_plants)
        SSE of each gain set on each plant, cm^2 (``inf`` where a run diverged).
    objective : {"mean", "worst", "cvar"}
        Mean over the plants, their maximum, or the conditional value at risk at ``level``:
        the mean of the ceil((1 - level) n_plants) largest SSEs (the discrete CVaR of a
        uniform ensemble, never fewer than one plant).
    level : float
        CVaR level in (0, 1).

    Returns
    -------
    ndarray, shape (n,)
        ``inf`` for a gain set that diverged on any plant: a robust design must be stable on
        all of them.
    """
    costs = np.asarray(costs, dtype=np.float64)
    if objective == "mean":
        out = costs.mean(axis=1)
    elif objective == "worst":
        out = costs.max(axis=1)
    elif objective == "cvar":
        tail = max(1, math.ceil((1.0 - level) * costs.shape[1] - 1e-9))
        out = np.sort(costs, axis=1)[:, -tail:].mean(axis=1)
    else:
        raise ValueError(f"objective must be one of ['mean', 'worst', 'cvar'] here, got {objective!r}")
    return np.where(np.isfinite(costs).all(axis=1), out, np.inf)
