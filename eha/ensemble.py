"""Plant uncertainty: ensembles of plants drawn around a nominal one, with their loads.

The draws come from a scrambled Latin hypercube (``scipy.stats.qmc``) over all perturbable
parameters and the load, always in the same dimension order and from the ensemble's own seed,
so that every controller, algorithm and optimiser seed sees the same plants (common random
numbers), and a parameter given zero width keeps its nominal value exactly.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .plant import PlantParams

UNCERTAIN_PARAMETERS: tuple[str, ...] = ("m", "f", "k", "kl", "kc", "Pa", "kv")
SAMPLING_METHODS = ("lhs", "sobol")


@dataclass(frozen=True)
class PlantEnsemble:
    """How to draw an ensemble of plants.

    Attributes
    ----------
    n_plants : int
        Members.
    spread : mapping of parameter name to float
        Relative half-width of each of m, f, k, kl, kc, Pa, kv: a member's value is
        nominal x (1 + spread x U(-1, 1)); missing names have zero width.
    load : (float, float) or None
        Range of the constant load force, N, drawn uniformly; ``None`` keeps the nominal load.
    seed : int
        Seed of the draw (independent of any optimiser seed).
    method : {"lhs", "sobol"}
        ``scipy.stats.qmc.LatinHypercube`` or ``Sobol`` (scrambled, both).
    """

    n_plants: int = 8
    spread: Mapping[str, float] = field(default_factory=dict)
    load: tuple[float, float] | None = None
    seed: int = 0
    method: str = "lhs"

    def __post_init__(self) -> None:
        if not (isinstance(self.n_plants, int | np.integer) and self.n_plants >= 1):
            raise ValueError(f"ensemble.n_plants must be an integer >= 1 (an ensemble needs a plant), "
                             f"got {self.n_plants!r}")
        unknown = sorted(set(self.spread) - set(UNCERTAIN_PARAMETERS))
        if unknown:
            raise ValueError(f"ensemble.spread has unknown parameters {unknown}; valid: {list(UNCERTAIN_PARAMETERS)}")
        for name, width in self.spread.items():
            if not (math.isfinite(width) and 0 <= width < 1):
                raise ValueError(f"ensemble.spread.{name} must be a relative half-width in [0, 1), got {width!r}")
        object.__setattr__(self, "spread", MappingProxyType({k: float(v) for k, v in self.spread.items()}))
        if self.load is not None:
            low, high = (float(v) for v in self.load)
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ValueError(f"ensemble.load must be [low, high] finite forces in N with low <= high, "
                                 f"got {list(self.load)}")
            object.__setattr__(self, "load", (low, high))
        if self.method not in SAMPLING_METHODS:
            raise ValueError(f"ensemble.method must be one of {list(SAMPLING_METHODS)}, got {self.method!r}")
        if not (isinstance(self.seed, int | np.integer) and self.seed >= 0):
            raise ValueError(f"ensemble.seed must be an integer >= 0, got {self.seed!r}")

    def unit_samples(self) -> np.ndarray:
        """The (n_plants, 8) design in [0, 1): columns m, f, k, kl, kc, Pa, kv, load."""
        from scipy.stats import qmc  # here: scipy.stats takes 1.4 s to import, a third of ``import eha``

        d = len(UNCERTAIN_PARAMETERS) + 1
        engine = (qmc.LatinHypercube(d, rng=self.seed) if self.method == "lhs"
                  else qmc.Sobol(d, rng=self.seed))
        return engine.random(self.n_plants)

    def draw(self, plant: PlantParams, load: float) -> Ensemble:
        """The members around ``plant`` with nominal constant load ``load`` (N)."""
        u = self.unit_samples()
        plants = []
        for row in u:
            changes = {name: getattr(plant, name) * (1.0 + self.spread.get(name, 0.0) * (2.0 * row[i] - 1.0))
                       for i, name in enumerate(UNCERTAIN_PARAMETERS)}
            plants.append(replace(plant, **changes))
        if self.load is None:
            loads = np.full(self.n_plants, float(load))
        else:
            low, high = self.load
            loads = low + (high - low) * u[:, -1]
        return Ensemble(tuple(plants), loads)


@dataclass(frozen=True)
class Ensemble:
    """Drawn members: true plants and their constant loads (N)."""

    plants: tuple[PlantParams, ...]
    loads: np.ndarray

    def __len__(self) -> int:
        return len(self.plants)

    def packed(self) -> np.ndarray:
        """(n_plants, 9) parameters in the kernels' order."""
        return np.vstack([p.packed() for p in self.plants])

    def digest(self) -> str:
        """SHA-256 of the members' numbers: equal digests, the same plants."""
        h = hashlib.sha256(self.packed().tobytes())
        h.update(np.asarray(self.loads, dtype=np.float64).tobytes())
        return h.hexdigest()[:16]
