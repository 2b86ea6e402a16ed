"""Structured config schemas (types), range checks, and builders of the eha objects.

OmegaConf enforces the types declared here (a string where a number belongs fails with the
key's full name); :func:`validate` checks ranges and choices, so a sweep can be refused before
any of its jobs starts.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

import eha
from eha.optim import ALGORITHMS, VARIANTS, default_options


@dataclass
class PlantConf:
    m: float = MISSING
    s: float = MISSING
    f: float = MISSING
    k: float = MISSING
    w: float = MISSING
    Pa: float = MISSING
    cd: float = MISSING
    kl: float = MISSING
    kv: float = MISSING
    kc: float = MISSING
    rho: float = MISSING
    u_max: Optional[float] = 10.0


@dataclass
class ControllerConf:
    name: str = MISSING
    bounds: dict[str, list[float]] = MISSING
    disturbance_feedforward: bool = MISSING
    phi: float = 1.0
    pressure_floor: float = 1e-6


@dataclass
class AlgoConf:
    name: str = MISSING
    variant: str = "paper"
    options: dict[str, Optional[float]] = field(default_factory=dict)


@dataclass
class ReferenceConf:
    kind: str = MISSING
    amplitude: float = 1.0
    period: float = 4.0
    omega: float = 20.0
    time: float = 0.0


@dataclass
class SolverConf:
    """Integrator tolerances (eha.SolverSettings); tighten rtol for poorly damped gains."""

    rtol: float = 1e-5
    atol: list[float] = field(default_factory=lambda: [1e-7, 1e-6, 1e-3, 1e-9])
    h_max: float = 0.05
    max_steps: int = 200_000


@dataclass
class PipelineConf:
    plant: PlantConf = MISSING
    controller: ControllerConf = MISSING
    algo: AlgoConf = MISSING
    reference: ReferenceConf = MISSING
    solver: SolverConf = field(default_factory=SolverConf)
    name: str = "default"
    disturbance: float = 10500.0
    duration: float = 8.0
    sample_time: float = 0.001
    particles: int = 25
    iterations: int = 50
    seed: int = 0
    record_population: bool = True
    force: bool = False
    gains: Optional[list[float]] = None


def register_schemas() -> None:
    """Put the schemas in Hydra's ConfigStore, where conf/*.yaml find them as defaults."""
    cs = ConfigStore.instance()
    cs.store(name="schema", node=PipelineConf)
    cs.store(group="plant", name="base_plant", node=PlantConf)
    cs.store(group="controller", name="base_controller", node=ControllerConf)
    cs.store(group="algo", name="base_algo", node=AlgoConf)
    cs.store(group="reference", name="base_reference", node=ReferenceConf)


def _choice(key: str, value: Any, choices: tuple[str, ...] | list[str]) -> None:
    if value not in choices:
        raise ValueError(f"{key} must be one of {list(choices)}, got {value!r}")


def _integer_at_least(key: str, value: Any, low: int) -> None:
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
        raise ValueError(f"{key} must be an integer >= {low}, got {value!r}")


def build_scenario(cfg: DictConfig) -> eha.Scenario:
    """The :class:`eha.Scenario` of a config; ValueError naming the bad key otherwise."""
    plant = eha.PlantParams(**OmegaConf.to_container(cfg.plant, resolve=True))
    ref_cfg = cfg.reference
    _choice("reference.kind", ref_cfg.kind, sorted(eha.REFERENCES))
    if ref_cfg.kind == "square":
        reference = eha.ShapedSquareWave(ref_cfg.amplitude, ref_cfg.period, ref_cfg.omega)
    elif ref_cfg.kind == "step":
        reference = eha.FilteredStep(ref_cfg.amplitude, ref_cfg.time, ref_cfg.omega)
    else:
        reference = eha.Sine(ref_cfg.amplitude, ref_cfg.period)
    sol = cfg.solver
    solver = eha.SolverSettings(rtol=float(sol.rtol), atol=tuple(float(a) for a in sol.atol),
                                h_max=float(sol.h_max), max_steps=int(sol.max_steps))
    return eha.Scenario(plant=plant, reference=reference, disturbance=float(cfg.disturbance),
                        duration=float(cfg.duration), sample_time=float(cfg.sample_time), solver=solver)


def build_controller(cfg: DictConfig) -> eha.SlidingModeController:
    """The controller object of a config, with its bounds and switches."""
    c = cfg.controller
    _choice("controller.name", c.name, sorted(eha.CONTROLLERS))
    bounds = {}
    for gain in eha.GAIN_NAMES:
        if gain not in c.bounds:
            raise ValueError(f"controller.bounds.{gain} is missing; bounds need {list(eha.GAIN_NAMES)}")
        pair = list(c.bounds[gain])
        if len(pair) != 2:
            raise ValueError(f"controller.bounds.{gain} must be [low, high], got {pair}")
        bounds[gain] = (float(pair[0]), float(pair[1]))
    extra = sorted(set(c.bounds) - set(eha.GAIN_NAMES))
    if extra:
        raise ValueError(f"controller.bounds has unknown gains {extra}; valid: {list(eha.GAIN_NAMES)}")
    return eha.CONTROLLERS[c.name](bounds=bounds, disturbance_feedforward=bool(c.disturbance_feedforward),
                                   phi=float(c.phi), pressure_floor=float(c.pressure_floor))


def algo_options(cfg: DictConfig) -> dict[str, float]:
    """The optimiser constants actually used: the variant's defaults updated by non-null keys."""
    a = cfg.algo
    _choice("algo.name", a.name, ALGORITHMS)
    _choice("algo.variant", a.variant, VARIANTS)
    options = default_options(a.name, a.variant)
    for key, value in (a.options or {}).items():
        if key not in options:
            raise ValueError(
                f"algo.options.{key} is not an option of {a.name} ({a.variant}); valid: {sorted(options)}"
            )
        if value is not None:
            options[key] = float(value)
    return options


def validate(cfg: DictConfig, *, command: str = "run") -> None:
    """Check every range and choice of a composed config; ValueError naming the key."""
    _integer_at_least("particles", cfg.particles, 1)
    _integer_at_least("iterations", cfg.iterations, 1)
    _integer_at_least("seed", cfg.seed, 0)
    if not str(cfg.name) or "/" in str(cfg.name):
        raise ValueError(f"name must be a non-empty folder name without '/', got {cfg.name!r}")
    build_scenario(cfg)
    controller = build_controller(cfg)
    algo_options(cfg)
    if command == "evaluate":
        if cfg.gains is None:
            raise ValueError(f"gains is required for evaluate: gains=[c1,c2,Q,K] for {controller.name}")
        gains = list(cfg.gains)
        if len(gains) != len(eha.GAIN_NAMES) or not all(math.isfinite(float(g)) for g in gains):
            raise ValueError(f"gains must be 4 finite numbers [c1,c2,Q,K], got {gains}")


def job_config(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config that determines a job's result (no hydra, no bookkeeping keys)."""
    container = OmegaConf.to_container(
        OmegaConf.masked_copy(cfg, [k for k in cfg.keys() if k != "hydra"]), resolve=True)
    assert isinstance(container, dict)
    for key in ("force", "gains", "name", "experiment", "budget"):
        container.pop(key, None)
    return container


def config_hash(cfg: DictConfig) -> str:
    """SHA-256 of :func:`job_config` plus the package version: equal hashes, equal results."""
    payload = json.dumps({"config": job_config(cfg), "version": eha.__version__}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()
