"""EHA closed-loop simulation under sliding mode control: plant, references, controllers,
a compiled stiff integrator and the metrics of the seed paper."""

from importlib.metadata import PackageNotFoundError, version

from . import _jit  # noqa: F401  (numba options and cache folder, before any kernel)
from .controllers import CONTROLLERS, CSMC, GAIN_NAMES, MSMC, SlidingModeController, make_controller
from .ensemble import UNCERTAIN_PARAMETERS, Ensemble, PlantEnsemble
from .load import LOAD_PROFILES, LoadProfile
from .metrics import METRIC_NAMES, compute_metrics
from .plant import PlantParams
from .reference import REFERENCES, FilteredStep, ShapedSquareWave, Sine, evaluate_reference
from .scenario import Scenario, SolverSettings
from .simulator import BatchResult, Trajectory, simulate, sse, sse_batch, sse_ensemble

try:
    __version__ = version("eha-smc-tuning")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0+unknown"

__all__ = [
    "CONTROLLERS", "CSMC", "GAIN_NAMES", "LOAD_PROFILES", "MSMC", "METRIC_NAMES", "REFERENCES",
    "UNCERTAIN_PARAMETERS", "BatchResult", "Ensemble", "FilteredStep", "LoadProfile", "PlantEnsemble",
    "PlantParams", "Scenario", "ShapedSquareWave", "Sine", "SlidingModeController",
    "SolverSettings", "Trajectory", "compute_metrics", "evaluate_reference", "make_controller",
    "simulate", "sse", "sse_batch", "sse_ensemble",
]
