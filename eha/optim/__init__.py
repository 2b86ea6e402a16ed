"""PSO, GSA and PSO-GSA behind one seeded batch interface.

>>> from eha.optim import minimize
>>> res = minimize(f, bounds, "psogsa", particles=50, iterations=1000, rng=0)

See :func:`minimize` for the interface and :mod:`eha.optim.pso`,
:mod:`eha.optim.gsa`, :mod:`eha.optim.psogsa` for the algorithms and how each
``reference_code`` variant differs from its paper.
"""

from ._common import ALGORITHMS, VARIANTS, IterationState, OptimResult
from ._minimize import default_options, minimize

__all__ = ["ALGORITHMS", "VARIANTS", "IterationState", "OptimResult", "default_options", "minimize"]
