"""A job's own bookkeeping (``pipeline.job``), apart from the sweeps that run it."""

from __future__ import annotations

import copy
import logging

import numpy as np
import pytest
from omegaconf import OmegaConf

from eha.integrator import DIVERGED, OK, STEP_LIMIT, STEP_UNDERFLOW
from pipeline.job import _configure_logging, _Progress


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


@pytest.mark.parametrize("verbose", [False, True, "pipeline.job", ["pipeline.job", "eha"]])
def test_a_childs_logging_is_the_one_hydra_sets_up_for_the_job(tmp_path, verbose):
    from hydra.core.utils import configure_log

    setup = {"version": 1, "formatters": {"simple": {"format": "[%(name)s][%(levelname)s] - %(message)s"}},
             "handlers": {"console": {"class": "logging.StreamHandler", "formatter": "simple",
                                      "stream": "ext://sys.stderr", "level": "WARNING"},
                          "file": {"class": "logging.FileHandler", "formatter": "simple",
                                   "filename": str(tmp_path / "job.log")}},
             "root": {"level": "INFO", "handlers": ["console", "file"]}, "disable_existing_loggers": False}
    names = ["", "pipeline.job", "eha"]

    def state() -> list:
        root = logging.getLogger()
        handlers = [(type(h).__name__, h.level, getattr(h, "baseFilename", None)) for h in root.handlers]
        return [handlers, [logging.getLogger(name).level for name in names]]

    saved = [(logging.getLogger(name), logging.getLogger(name).level, logging.getLogger(name).handlers[:])
             for name in names]
    try:
        configure_log(OmegaConf.create(copy.deepcopy(setup)), OmegaConf.create(verbose)
                      if isinstance(verbose, list) else verbose)
        hydras = state()
        for logger, level, _ in saved:  # as a fresh child has them
            logger.setLevel(level)
        _configure_logging((copy.deepcopy(setup), verbose))
        assert state() == hydras
        logging.getLogger("pipeline.job").info("iteration 1")
        assert "[pipeline.job][INFO] - iteration 1" in (tmp_path / "job.log").read_text()
    finally:
        for logger, level, handlers in saved:
            for handler in logger.handlers[:]:
                logger.removeHandler(handler)
                handler.close()
            logger.setLevel(level)
            for handler in handlers:
                logger.addHandler(handler)
