"""Load force profiles F_L(t): a constant (the paper's), a step change mid-run, a slow sine.

The load enters the plant, eq. (2), and, when the controller feeds it forward, the control
law. ``Scenario.disturbance`` is the constant part F0; a profile adds to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import kernel

CONSTANT, STEP, SINE = 0, 1, 2
LOAD_PROFILES = {"constant": CONSTANT, "step": STEP, "sine": SINE}


@dataclass(frozen=True)
class LoadProfile:
    """F_L(t) = F0 + ``step`` H(t - ``step_time``) (kind "step") or
    F0 + ``amplitude`` sin(2 pi t / ``period``) (kind "sine"); F0 for kind "constant".

    Attributes
    ----------
    kind : {"constant", "step", "sine"}
    step : float
        Size of the load change of kind "step", N (may be negative).
    step_time : float
        When it happens, s.
    amplitude : float
        Amplitude of kind "sine", N.
    period : float
        Period of kind "sine", s ("slowly varying": long against the 0.25 s settling).
    """

    kind: str = "constant"
    step: float = 0.0
    step_time: float = 4.0
    amplitude: float = 0.0
    period: float = 8.0

    def __post_init__(self) -> None:
        if self.kind not in LOAD_PROFILES:
            raise ValueError(f"load.kind must be one of {list(LOAD_PROFILES)}, got {self.kind!r}")
        for name in ("step", "amplitude"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"load.{name} must be a finite force in N, got {getattr(self, name)!r}")
        if not (math.isfinite(self.step_time) and self.step_time >= 0):
            raise ValueError(f"load.step_time must be a finite time >= 0 s, got {self.step_time!r}")
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"load.period must be a finite time > 0 s, got {self.period!r}")

    def packed(self) -> np.ndarray:
        """Settings in the order :func:`load_at` unpacks them."""
        return np.array([LOAD_PROFILES[self.kind], self.step, self.step_time, self.amplitude, self.period])

    def breakpoints(self, duration: float) -> np.ndarray:
        """Times in (0, duration) where F_L jumps, s: integrators end their steps there."""
        if self.kind == "step" and 0.0 < self.step_time < duration and self.step != 0.0:
            return np.array([self.step_time])
        return np.empty(0)


@kernel(inline="always")
def load_at(t, base, lp):
    """Load force F_L(t), N, for constant part ``base`` (N) and packed profile ``lp``."""
    kind = int(lp[0])
    if kind == CONSTANT:
        return base  # exactly the constant: the paper's runs stay bit for bit
    if kind == STEP:
        return base + lp[1] if t >= lp[2] else base
    return base + lp[3] * math.sin(2.0 * math.pi * t / lp[4])
