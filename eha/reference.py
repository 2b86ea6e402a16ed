"""Reference signals with exact derivatives up to the third, in closed form.

The default is the paper's "shaped square wave": a square wave passed through the critically
damped third-order filter w^3/(s + w)^3 from rest, evaluated edge by edge without integration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ._jit import kernel

SQUARE, STEP, SINE = 0, 1, 2

# Beyond this filter age (w (t - t_edge)) an edge's transient is below 1e-18 of its height,
# so it is exactly its height in float64; skipping its exponential saves time, not accuracy.
_SETTLED_AGE = 50.0


@dataclass(frozen=True)
class ShapedSquareWave:
    """Square wave, ``amplitude`` for (t mod period) < period/2 and 0 otherwise, filtered.

    Attributes
    ----------
    amplitude : float
        Height of the square wave, cm.
    period : float
        Period, s.
    omega : float
        Corner frequency w of the filter w^3/(s + w)^3, rad/s.
    """

    amplitude: float = 1.0
    period: float = 4.0
    omega: float = 20.0
    kind: ClassVar[int] = SQUARE
    name: ClassVar[str] = "square"

    def __post_init__(self) -> None:
        _check_positive("reference.period", self.period)
        _check_positive("reference.omega", self.omega)
        _check_finite("reference.amplitude", self.amplitude)

    def packed(self) -> np.ndarray:
        return np.array([self.kind, self.amplitude, self.period, self.omega, 0.0])

    def breakpoints(self, duration: float) -> np.ndarray:
        """Edge times in [0, duration), s: r''' jumps there, so the integrator restarts."""
        half = self.period / 2.0
        return np.arange(0.0, duration, half)


@dataclass(frozen=True)
class FilteredStep:
    """A step of ``amplitude`` at ``time`` through the same third-order filter."""

    amplitude: float = 1.0
    time: float = 0.0
    omega: float = 20.0
    kind: ClassVar[int] = STEP
    name: ClassVar[str] = "step"

    def __post_init__(self) -> None:
        _check_positive("reference.omega", self.omega)
        _check_finite("reference.amplitude", self.amplitude)
        if not (math.isfinite(self.time) and self.time >= 0):
            raise ValueError(f"reference.time must be a finite number >= 0, got {self.time!r}")

    def packed(self) -> np.ndarray:
        return np.array([self.kind, self.amplitude, 0.0, self.omega, self.time])

    def breakpoints(self, duration: float) -> np.ndarray:
        return np.array([self.time]) if self.time < duration else np.empty(0)


@dataclass(frozen=True)
class Sine:
    """``amplitude`` sin(2 pi t / period), smooth, with no breakpoints."""

    amplitude: float = 1.0
    period: float = 4.0
    kind: ClassVar[int] = SINE
    name: ClassVar[str] = "sine"

    def __post_init__(self) -> None:
        _check_positive("reference.period", self.period)
        _check_finite("reference.amplitude", self.amplitude)

    def packed(self) -> np.ndarray:
        return np.array([self.kind, self.amplitude, self.period, 0.0, 0.0])

    def breakpoints(self, duration: float) -> np.ndarray:
        return np.empty(0)


Reference = ShapedSquareWave | FilteredStep | Sine
REFERENCES: dict[str, type] = {cls.name: cls for cls in (ShapedSquareWave, FilteredStep, Sine)}


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _check_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


@kernel(inline="always")
def _filtered_edge(height, w, age):
    """Response of w^3/(s + w)^3 and its first three derivatives to a step of ``height``
    applied ``age`` seconds ago (age >= 0), from rest."""
    z = w * age
    if z > _SETTLED_AGE:
        return height, 0.0, 0.0, 0.0
    decay = math.exp(-z)
    half_z2 = 0.5 * z * z
    return (
        height * (1.0 - decay * (1.0 + z + half_z2)),
        height * w * decay * half_z2,
        height * w * w * decay * (z - half_z2),
        height * w * w * w * decay * (1.0 - 2.0 * z + half_z2),
    )


@kernel
def reference_at(t, ref):
    """Reference r(t) and its derivatives r', r'', r''' at time ``t`` (s) for packed ``ref``."""
    kind = int(ref[0])
    amplitude = ref[1]
    if kind == SINE:
        wn = 2.0 * math.pi / ref[2]
        sn, cs = math.sin(wn * t), math.cos(wn * t)
        return (amplitude * sn, amplitude * wn * cs, -amplitude * wn * wn * sn,
                -amplitude * wn * wn * wn * cs)
    w = ref[3]
    if kind == STEP:
        if t < ref[4]:
            return 0.0, 0.0, 0.0, 0.0
        return _filtered_edge(amplitude, w, t - ref[4])
    half = 0.5 * ref[2]
    r0 = r1 = r2 = r3 = 0.0
    n_edges = int(math.floor(t / half)) + 1 if t >= 0.0 else 0
    for j in range(n_edges):
        height = amplitude if j % 2 == 0 else -amplitude
        a0, a1, a2, a3 = _filtered_edge(height, w, t - j * half)
        r0 += a0
        r1 += a1
        r2 += a2
        r3 += a3
    return r0, r1, r2, r3


@kernel
def reference_series(t, ref):
    """Vectorised :func:`reference_at`: an (len(t), 4) array of r, r', r'', r'''."""
    out = np.empty((t.shape[0], 4))
    for i in range(t.shape[0]):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = reference_at(t[i], ref)
    return out


def evaluate_reference(reference: Reference, t: np.ndarray) -> np.ndarray:
    """Reference and derivatives at times ``t`` (s): columns r (cm), r' (cm/s), r'', r'''."""
    return reference_series(np.asarray(t, dtype=np.float64), reference.packed())
