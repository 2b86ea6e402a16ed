"""Sliding mode controllers: the paper's modified SMC (eq. 6, 11, 13) and a conventional SMC.

Both impose the constant-plus-proportional reaching law with a boundary layer, eq. (11),
S' = -Q sat(S/phi) - K S, on their own sliding variable S, through the plant model of
eq. (1)-(3). The tuned gains are always (c1, c2, Q, K).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from ._jit import kernel
from .branches import FREE, limited
from .plant import pressure_drop

MSMC_CODE, CSMC_CODE = 0, 1
GAIN_NAMES: tuple[str, ...] = ("c1", "c2", "Q", "K")


def _frozen(bounds: Mapping[str, tuple[float, float]]) -> Mapping[str, tuple[float, float]]:
    return MappingProxyType({k: (float(v[0]), float(v[1])) for k, v in bounds.items()})


@dataclass(frozen=True)
class SlidingModeController:
    """Common settings of both controllers.

    Attributes
    ----------
    bounds : mapping of gain name to (low, high)
        Search box of the tuned gains c1, c2, Q, K.
    disturbance_feedforward : bool
        Whether the control law includes the load force F_L (as eq. (13) prints it) or is
        designed on the model without the mismatched load.
    phi : float
        Boundary-layer thickness of sat(S/phi), in the units of S.
    pressure_floor : float
        Lower limit of Pa - x3 inside the control law's square root, N/cm^2, so that the
        input gain g stays finite when the load pressure reaches the supply pressure.
    load_estimate_factor : float
        What the controller knows about the load: with ``disturbance_feedforward`` the law
        uses this factor times the true load F_L(t) (1: exact knowledge, 0: none).
    sample_time : float or None
        Sampled-data control period Tc, s: the law is evaluated at t_k = k Tc on the states
        and reference there and its output held until t_{k+1} (zero-order hold), with the
        integral state z_{k+1} = z_k + Tc e1(t_k); ``None`` is continuous-time control.
    """

    bounds: Mapping[str, tuple[float, float]]
    disturbance_feedforward: bool
    phi: float = 1.0
    pressure_floor: float = 1e-6
    load_estimate_factor: float = 1.0
    sample_time: float | None = None
    name: str = field(default="", init=False)
    code: int = field(default=-1, init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "bounds", _frozen(self.bounds))
        if tuple(self.bounds) != GAIN_NAMES:
            raise ValueError(
                f"controller.bounds must have exactly the keys {list(GAIN_NAMES)} in that order, "
                f"got {list(self.bounds)}"
            )
        for gain, (low, high) in self.bounds.items():
            if not (math.isfinite(low) and math.isfinite(high)):
                raise ValueError(f"controller.bounds.{gain} must be finite, got [{low}, {high}]")
            if not low < high:
                raise ValueError(
                    f"controller.bounds.{gain}: lower bound {low} must be below upper bound {high}"
                )
        if not (math.isfinite(self.phi) and self.phi > 0):
            raise ValueError(f"controller.phi must be a finite number > 0, got {self.phi!r}")
        if not (math.isfinite(self.pressure_floor) and self.pressure_floor > 0):
            raise ValueError(
                f"controller.pressure_floor must be a finite number > 0, got {self.pressure_floor!r}"
            )
        if not (math.isfinite(self.load_estimate_factor) and self.load_estimate_factor >= 0):
            raise ValueError(
                f"controller.load_estimate_factor must be a finite number >= 0, got {self.load_estimate_factor!r}"
            )
        if self.sample_time is not None and not (math.isfinite(self.sample_time) and self.sample_time > 0):
            raise ValueError(
                f"controller.sample_time must be a finite number of seconds > 0 or null (continuous), "
                f"got {self.sample_time!r}"
            )

    @property
    def gain_names(self) -> tuple[str, ...]:
        return GAIN_NAMES

    def bounds_array(self) -> np.ndarray:
        """Search bounds as a (4, 2) array of [low, high] in gain order."""
        return np.array([self.bounds[g] for g in GAIN_NAMES], dtype=np.float64)

    def __reduce__(self) -> tuple[Any, ...]:
        # pickle's own code cannot pickle the read-only view of the bounds: the constructor,
        # which makes the view again, from the init fields
        return _rebuilt, (type(self), {f.name: dict(self.bounds) if f.name == "bounds" else getattr(self, f.name)
                                       for f in fields(self) if f.init})

    def packed(self) -> np.ndarray:
        """Settings in the order the compiled control law unpacks them (all six by position in
        :func:`setting_values` too: a new field goes there as well)."""
        return np.array([self.code, float(self.disturbance_feedforward), self.phi, self.pressure_floor,
                         self.load_estimate_factor, self.sample_time or 0.0])


@dataclass(frozen=True)
class MSMC(SlidingModeController):
    """Modified SMC of the seed paper, S = x2 + x3 + c1 e1 + c2 int(e1), eq. (6)."""

    bounds: Mapping[str, tuple[float, float]] = field(
        default_factory=lambda: {"c1": (0.0, 1e3), "c2": (0.0, 1e4), "Q": (0.0, 1e5), "K": (0.0, 1e3)}
    )
    disturbance_feedforward: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", "msmc")
        object.__setattr__(self, "code", MSMC_CODE)
        super().__post_init__()


@dataclass(frozen=True)
class CSMC(SlidingModeController):
    """Conventional SMC benchmark: S = e3 + c2 e2 + c1 e1 on the model's tracking errors."""

    bounds: Mapping[str, tuple[float, float]] = field(
        default_factory=lambda: {"c1": (0.0, 1e5), "c2": (0.0, 1e3), "Q": (0.0, 1e6), "K": (0.0, 1e3)}
    )
    disturbance_feedforward: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", "csmc")
        object.__setattr__(self, "code", CSMC_CODE)
        super().__post_init__()


CONTROLLERS: dict[str, type[SlidingModeController]] = {"msmc": MSMC, "csmc": CSMC}


def _rebuilt(cls: type[SlidingModeController], settings: dict[str, Any]) -> SlidingModeController:
    """A pickled controller, made again (:meth:`SlidingModeController.__reduce__`)."""
    return cls(**settings)


def make_controller(controller: str | SlidingModeController) -> SlidingModeController:
    """A controller object from a name ("msmc", "csmc") or the object itself."""
    if isinstance(controller, SlidingModeController):
        return controller
    if isinstance(controller, str) and controller.lower() in CONTROLLERS:
        return CONTROLLERS[controller.lower()]()
    raise ValueError(f"controller must be one of {sorted(CONTROLLERS)} or a controller object, got {controller!r}")


@kernel(inline="always")
def setting_values(ctrl):
    """The packed settings as a tuple of values (see eha.plant.parameter_values)."""
    return (ctrl[0], ctrl[1], ctrl[2], ctrl[3], ctrl[4], ctrl[5])


@kernel(inline="always")
def input_gain(x3, demand, p, floor):
    """The input gain g of eq. (3) that a law divides its demand by, N/(cm^2 s V), for a
    valve flow of the sign of ``demand`` (a symmetric valve retracts through Pa + x3), with
    Pa -+ x3 kept above ``floor``; and d(ln g)/dx3, cm^2/N (0 where the floor holds)."""
    drop = pressure_drop(x3, demand, p)
    g = (p[6] / p[5]) * p[7] * math.sqrt(max(drop, floor) / 2.0)
    if drop <= floor:
        return g, 0.0
    return g, (0.5 if (p[9] != 0.0 and demand < 0.0) else -0.5) / drop


@kernel(inline="always")
def control_law(x1, x2, x3, z, r, r1, r2, r3, gains, ctrl, load, p, layer=FREE):
    """Valve demand u (V, before saturation) and sliding variable S of either controller.

    ``z`` is the integral of e1 = x1 - r (cm s), ``r1..r3`` the reference derivatives, ``load``
    the true load force (N), fed forward times the load estimate factor when the controller
    does; ``p`` the plant model the law is designed on (packed PlantParams, which need not be
    the true plant's); ``layer`` the branch of sat(S/phi) (FREE: the one S is on).
    """
    m, s, f, k, kl, kc = p[0], p[1], p[2], p[3], p[4], p[5]
    c1, c2, Q, K = gains[0], gains[1], gains[2], gains[3]
    code, phi, floor = int(ctrl[0]), ctrl[2], ctrl[3]
    f_ff = ctrl[4] * load if ctrl[1] != 0.0 else 0.0
    e1 = x1 - r
    if code == MSMC_CODE:
        S = x2 + x3 + c1 * e1 + c2 * z  # (6)
        demand = (  # (13) times g, with the reaching law (11)
            -Q * limited(S / phi, 1.0, layer) - K * S
            + (k / m) * x1 + (f / m) * x2 - (s / m) * x3 + f_ff / m
            + (s / kc) * x2 + (kl / kc) * x3
            - c1 * x2 + c1 * r1 - c2 * x1 + c2 * r
        )
        scale = 1.0
    else:
        a = (-k * x1 - f * x2 + s * x3 - f_ff) / m  # the model's acceleration, eq. (2)
        e2 = x2 - r1
        e3 = a - r2
        S = e3 + c2 * e2 + c1 * e1
        demand = (
            -Q * limited(S / phi, 1.0, layer) - K * S - c2 * e3 - c1 * e2 + r3
            + (k / m) * x2 + (f / m) * a + (s / m) * ((s / kc) * x2 + (kl / kc) * x3)
        )
        scale = s / m
    # u < 0 exactly when the demand is (g > 0)
    g, _ = input_gain(x3, demand, p, floor)
    u = demand / (scale * g)  # 1.0 * g is g exactly: the MSMC's u is unchanged
    return u, S
