"""Electro-hydraulic actuator: Table I parameters and the open-loop dynamics, eq. (1)-(3).

Units throughout: N, cm, s (pressure in N/cm^2, flow in cm^3/s, valve input in V).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import kernel

# Positions of the packed parameter vector read by the compiled kernels.
M, S_AREA, F_VISC, K_ELASTIC, K_LEAK, K_C, C_FLOW, K_V, P_SUPPLY, VALVE_FLOW = range(10)
#: How the valve's flow depends on the load pressure: eq. (3) as printed, sqrt(Pa - x3) for
#: either sign of u, or a symmetric critically lapped valve, sqrt(Pa + x3) for u < 0.
VALVE_FLOWS = {"paper": 0, "symmetric": 1}


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the EHA servo system (seed paper, Table I).

    Attributes
    ----------
    m : float
        Load at the rod, N s^2/cm.
    s : float
        Piston area, cm^2.
    f : float
        Viscous friction coefficient, N s/cm.
    k : float
        Aerodynamic elastic force coefficient, N/cm.
    w : float
        Valve port width, cm.
    Pa : float
        Supply pressure, N/cm^2.
    cd : float
        Discharge (volumetric flow) coefficient of the valve port, dimensionless.
    kl : float
        Internal leakage coefficient, cm^5/(N s).
    kv : float
        Servo-valve gain, cm/V.
    kc : float
        Coefficient involving bulk modulus and actuator volume, cm^5/N.
    rho : float
        Oil density, N s^2/cm^4.
    u_max : float or None
        Servo-valve input saturation |u| <= u_max, V; ``None`` disables it.
    valve_flow : {"paper", "symmetric"}
        Pressure drop of the valve's flow: (Pa - x3)/2 whatever the sign of u, as eq. (3)
        prints, or (Pa - sign(u) x3)/2, the retraction flow of a symmetric valve.
    """

    m: float = 0.33
    s: float = 10.0
    f: float = 27.5
    k: float = 1000.0
    w: float = 0.05
    Pa: float = 2100.0
    cd: float = 0.63
    kl: float = 2.38e-3
    kv: float = 0.017
    kc: float = 2.5e-4
    rho: float = 8.87e-7
    u_max: float | None = 10.0
    valve_flow: str = "paper"

    def __post_init__(self) -> None:
        if self.valve_flow not in VALVE_FLOWS:
            raise ValueError(f"plant.valve_flow must be one of {list(VALVE_FLOWS)}, got {self.valve_flow!r}")
        for name in ("m", "s", "w", "Pa", "cd", "kv", "kc", "rho"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"plant.{name} must be a finite number > 0, got {value!r}")
        for name in ("f", "k", "kl"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"plant.{name} must be a finite number >= 0, got {value!r}")
        if self.u_max is not None and not (math.isfinite(self.u_max) and self.u_max > 0):
            raise ValueError(f"plant.u_max must be a number > 0 or null, got {self.u_max!r}")

    @property
    def c(self) -> float:
        """Orifice flow constant c = cd w sqrt(2/rho), cm^2 sqrt(cm^2/(N s^2))... about 47.3.

        From the orifice law Q = cd w xv sqrt(2 dP / rho) with dP = (Pa - x3)/2, which is
        the form eq. (3) takes with c sqrt((Pa - x3)/2).
        """
        return self.cd * self.w * math.sqrt(2.0 / self.rho)

    @property
    def saturation(self) -> float:
        """The valve input limit as a number (``inf`` when saturation is disabled), V."""
        return math.inf if self.u_max is None else float(self.u_max)

    def packed(self) -> np.ndarray:
        """Parameters in the order the compiled kernels unpack them (all ten by position in
        :func:`parameter_values` too: a new field goes there as well)."""
        return np.array(
            [self.m, self.s, self.f, self.k, self.kl, self.kc, self.c, self.kv, self.Pa,
             VALVE_FLOWS[self.valve_flow]],
            dtype=np.float64,
        )


@kernel(inline="always")
def parameter_values(p):
    """The packed parameters as a tuple of values: an integrator's step loop reads them so,
    not from an array that its work buffers might alias, so that the compiler keeps their
    quotients (k/m, s/kc, ...) out of the loop."""
    return (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9])


@kernel(inline="always")
def pressure_drop(x3, u, p):
    """Twice the valve's pressure drop in eq. (3), N/cm^2, for a valve input of the sign of
    ``u``: Pa - x3, or Pa + x3 when a symmetric valve retracts (u < 0)."""
    return p[8] + x3 if (p[9] != 0.0 and u < 0.0) else p[8] - x3


@kernel(inline="always")
def plant_derivatives(x1, x2, x3, u, load, p):
    """Right-hand side of eq. (1)-(3) for valve input ``u`` (V) and load force ``load`` (N).

    Returns ``(x1', x2', x3')`` in cm/s, cm/s^2 and N/(cm^2 s).
    """
    m, s, f, k, kl, kc, c, kv = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    drop = pressure_drop(x3, u, p)
    dx1 = x2  # (1)
    dx2 = (-k * x1 - f * x2 + s * x3 - load) / m  # (2)
    dx3 = -(s / kc) * x2 - (kl / kc) * x3 + (c / kc) * math.sqrt(max(drop, 0.0) / 2.0) * kv * u  # (3)
    return dx1, dx2, dx3
