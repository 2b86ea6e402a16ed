"""A scenario: everything about a closed-loop run except the controller and its gains."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .load import LoadProfile
from .plant import PlantParams
from .reference import Reference, ShapedSquareWave


#: ``solver.method`` choices: RODAS for every step, DOP853 where the loop is not stiff, and
#: with that the matrix exponential where it is affine.
METHODS = ("rodas", "auto", "expm")


@dataclass(frozen=True)
class SolverSettings:
    """Tolerances of the Rosenbrock integrator, chosen by measurement (see the README).

    Attributes
    ----------
    rtol : float
        Relative local error tolerance.
    atol : tuple of float
        Absolute tolerance of x1 (cm), x2 (cm/s), x3 (N/cm^2), int(e1) (cm s).
    h_max : float
        Largest step, s.
    max_steps : int
        Step budget per run; a run that needs more is scored ``inf`` and flagged.
    position_limit : float
        |x1| above this, cm, is divergence.
    sampled_rtol : float
        Relative tolerance of the explicit integrator between the samples of a sampled-data
        controller (its absolute tolerances are the first three of ``atol``). Tighter than
        ``rtol`` because a held input forces a step per sample anyway: 1e-6 costs 20 % more
        steps than 1e-5 and keeps poorly damped runs within 0.02 % of a converged solution
        (0.13 % at 1e-5).
    method : str
        ``"expm"`` (default since 0.4.0): ``"auto"``, and exact steps of the matrix
        exponential on the sample grid wherever the loop is affine (the valve off its limits,
        S on one branch of sat(S/phi), the law's square root the plant's; :mod:`eha.affine`),
        5x faster than ``"auto"`` at the CSMC's ringing optimum. ``"auto"`` (the default of
        0.3.0): where S is outside the boundary layer (the reaching law's stiffness gone),
        DOP853 steps wherever they come out at least twice as long as RODAS's; RODAS steps
        elsewhere (:data:`eha.integrator.integrate_auto`). ``"rodas"``: every step is a RODAS
        step (the default of 0.2.0).
    explicit_rtol : float
        Relative tolerance of the DOP853 steps under ``"auto"`` and ``"expm"`` (absolute ones:
        ``atol``).
        Tighter than ``rtol``: at the CSMC's ringing optimum (400 periods of an undamped
        oscillation) the explicit steps' error accumulates; 1e-6 keeps the SSE within 3e-4
        of the converged one there, 1e-4 does not keep it within 1e-3
        (``tests/eha/test_dop853.py``).
    """

    rtol: float = 1e-5
    atol: tuple[float, float, float, float] = (1e-7, 1e-6, 1e-3, 1e-9)
    h_max: float = 0.05
    max_steps: int = 200_000
    position_limit: float = 1e3
    sampled_rtol: float = 1e-6
    method: str = "expm"
    explicit_rtol: float = 1e-6

    def __post_init__(self) -> None:
        if not (0 < self.rtol < 1):
            raise ValueError(f"solver.rtol must be in (0, 1), got {self.rtol!r}")
        if len(self.atol) != 4 or not all(a > 0 for a in self.atol):
            raise ValueError(f"solver.atol must be 4 numbers > 0, got {self.atol!r}")
        if not self.h_max > 0:
            raise ValueError(f"solver.h_max must be > 0, got {self.h_max!r}")
        if not (int(self.max_steps) == self.max_steps and self.max_steps >= 1):
            raise ValueError(f"solver.max_steps must be an integer >= 1, got {self.max_steps!r}")
        if not (0 < self.sampled_rtol < 1):
            raise ValueError(f"solver.sampled_rtol must be in (0, 1), got {self.sampled_rtol!r}")
        if self.method not in METHODS:
            raise ValueError(f"solver.method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if not (0 < self.explicit_rtol < 1):
            raise ValueError(f"solver.explicit_rtol must be in (0, 1), got {self.explicit_rtol!r}")
        if not self.position_limit > 0:
            raise ValueError(f"solver.position_limit must be > 0, got {self.position_limit!r}")


@dataclass(frozen=True)
class Scenario:
    """Plant, reference, load and run settings of a closed-loop experiment.

    ``Scenario()`` is the paper's setting: Table I plant with a 10 V valve limit, the shaped
    square wave (1 cm, 4 s, 20 rad/s), a constant 10500 N load from t = 0, 8 s sampled at 1 ms.

    Attributes
    ----------
    plant : PlantParams
    reference : ShapedSquareWave, FilteredStep or Sine
    disturbance : float
        Constant load force F_L (the constant part F0 under a load profile), N.
    load : LoadProfile
        How the load varies on top of ``disturbance`` (default: it does not).
    model_plant : PlantParams or None
        The plant model the controller is designed on, when it differs from the true
        ``plant`` (plant uncertainty); ``None``: the controller knows the plant exactly.
    duration : float
        Run length T, s.
    sample_time : float
        Sampling period Ts of the SSE, s; T/Ts must be a whole number.
    solver : SolverSettings
    """

    plant: PlantParams = field(default_factory=PlantParams)
    reference: Reference = field(default_factory=ShapedSquareWave)
    disturbance: float = 10500.0
    duration: float = 8.0
    sample_time: float = 1e-3
    solver: SolverSettings = field(default_factory=SolverSettings)
    load: LoadProfile = field(default_factory=LoadProfile)
    model_plant: PlantParams | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.disturbance):
            raise ValueError(f"disturbance must be a finite force in N, got {self.disturbance!r}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a finite number of seconds > 0, got {self.duration!r}")
        if not (math.isfinite(self.sample_time) and 0 < self.sample_time <= self.duration):
            raise ValueError(
                f"sample_time must be in (0, duration={self.duration}] s, got {self.sample_time!r}"
            )
        ratio = self.duration / self.sample_time
        if abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ValueError(
                f"duration/sample_time must be a whole number of samples, got "
                f"{self.duration}/{self.sample_time} = {ratio}"
            )

    @property
    def n_samples(self) -> int:
        """Number of SSE samples t_k = k Ts, k = 0 .. n_samples - 1."""
        return int(round(self.duration / self.sample_time))

    def sample_times(self) -> np.ndarray:
        return np.arange(self.n_samples) * self.sample_time

    @property
    def controller_model(self) -> PlantParams:
        """The plant the controller is designed on."""
        return self.plant if self.model_plant is None else self.model_plant

    def breakpoints(self) -> np.ndarray:
        """Times in (0, duration) where the reference's third derivative or the load jumps, s."""
        edges = self.reference.breakpoints(self.duration)
        edges = edges[edges > 0.0]  # the run starts at 0 anyway (a filtered step's may be later)
        return np.unique(np.concatenate([edges, self.load.breakpoints(self.duration)]).astype(np.float64))
