"""A job's own bookkeeping (``pipeline.job``), apart from the sweeps that run it."""

from __future__ import annotations

import numpy as np

from eha.integrator import DIVERGED, OK, STEP_LIMIT, STEP_UNDERFLOW
from pipeline.job import _Progress


def test_progress_counts_each_solver_outcome_and_the_costs_that_failed():
    sent = []
    progress = _Progress(sent.append)
    # a nominal batch: one status a gain set
    progress.count(np.array([OK, DIVERGED, OK, STEP_LIMIT]), np.array([1.0, np.inf, np.nan, np.inf]))
    # an ensemble batch: a status a gain set and plant, and one aggregated cost a gain set
    progress.count(np.array([[OK, OK], [OK, STEP_UNDERFLOW], [OK, OK]]), np.array([2.0, np.inf, 3.0]))
    progress.count(np.array([OK, OK]), np.array([1.0, 2.0]))
    assert progress.solver_status == {"ok": 9, "diverged": 1, "step limit": 1, "step underflow": 1,
                                      "non-finite cost": 1}  # the NaN of a run that ended ok
    assert progress.diverged == 4
    progress.iteration(nfev=9, best=1.0)
    assert sent == [{"kind": "progress", "nfev": 9, "diverged": 4, "solver_status": progress.solver_status,
                     "history": [1.0]}]
