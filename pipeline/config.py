"""Structured config schemas (types), range checks, and builders of the eha objects.

OmegaConf enforces the types declared here (a string where a number belongs fails with the
key's full name); :func:`validate` checks ranges and choices, so a sweep can be refused before
any of its jobs starts.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import re
import typing
import warnings
from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, Container, DictConfig, ListConfig, Node, OmegaConf, ValueNode

import eha
from eha.optim import ALGORITHMS, VARIANTS, default_options, min_particles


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
    valve_flow: str = "paper"  # paper: sqrt(Pa - x3) for either sign of u; symmetric


@dataclass
class ControllerConf:
    name: str = MISSING
    bounds: dict[str, list[float]] = MISSING
    disturbance_feedforward: bool = MISSING
    phi: float = 1.0
    pressure_floor: float = 1e-6
    load_estimate_factor: float = 1.0  # feedforward uses this x the true load
    sample_time: Optional[float] = None  # controller period Tc, s; null: continuous


@dataclass
class LoadConf:
    """Load profile on top of ``disturbance`` (eha.LoadProfile)."""

    kind: str = "constant"
    step: float = 0.0
    step_time: float = 4.0
    amplitude: float = 0.0
    period: float = 8.0


def _spread(width: float) -> dict[str, float]:
    return {name: width for name in eha.UNCERTAIN_PARAMETERS}


@dataclass
class EnsembleConf:
    """Plants drawn around Table I for a robust objective (eha.PlantEnsemble)."""

    n_plants: int = 8
    spread: dict[str, float] = field(default_factory=lambda: _spread(0.2))
    load: Optional[list[float]] = field(default_factory=lambda: [0.0, 15000.0])
    seed: int = 1
    method: str = "lhs"


@dataclass
class StressConf:
    """A condition the best gains are also scored under; null keys keep the job's own."""

    label: str = MISSING
    sample_time: Optional[float] = None  # 0: continuous control
    load_estimate_factor: Optional[float] = None
    load: Optional[LoadConf] = None


@dataclass
class ValidationConf(EnsembleConf):
    """The held-out ensemble every job's best gains are scored on (never tuned on: its own
    seed), and the stress conditions it is scored under besides the job's own."""

    n_plants: int = 32
    seed: int = 2
    stress: list[StressConf] = field(default_factory=list)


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
    sampled_rtol: float = 1e-6  # between the samples of a digital controller
    method: str = "expm"  # expm (auto + exact steps where the loop is affine) | auto (DOP853 off the layer) | rodas
    explicit_rtol: float = 1e-6  # of the DOP853 steps under methods auto and expm


@dataclass
class RunnerConf:
    """How jobs run. Nothing here changes a result, so none of it is in the config hash."""

    retries: int = 1  # reruns of a job whose process a signal ended (the OOM killer, kill -9)
    lock_wait: float = 0.0  # s to wait for a folder another sweep holds; 0: exit at once
    check_limits: bool = True  # refuse a job estimated beyond max_memory_gb or max_job_hours
    max_memory_gb: Optional[float] = None  # per job; null: available memory / parallel jobs
    max_job_hours: float = 6.0  # estimated run time of one job beyond which it is refused
    isolate: bool = True  # each job in a forked child: a signal ends that job only
    on_conflict: str = "refuse"  # a folder holds a finished result of another config: refuse | replace


@dataclass
class PipelineConf:
    plant: PlantConf = MISSING
    controller: ControllerConf = MISSING
    algo: AlgoConf = MISSING
    reference: ReferenceConf = MISSING
    solver: SolverConf = field(default_factory=SolverConf)
    load: LoadConf = field(default_factory=LoadConf)
    objective: str = "nominal"
    cvar_level: float = 0.9
    ensemble: EnsembleConf = field(default_factory=EnsembleConf)
    validation: ValidationConf = field(default_factory=ValidationConf)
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
    runner: RunnerConf = field(default_factory=RunnerConf)


def register_schemas() -> None:
    """Put the schemas in Hydra's ConfigStore, where conf/*.yaml find them as defaults.

    They live in their own group ``schema`` (``/schema/algo@_here_`` in a config's defaults),
    not beside the choices of a group, so that ``algo=glob(*)`` lists only real choices.
    """
    cs = ConfigStore.instance()
    cs.store(group="schema", name="pipeline", node=PipelineConf)
    cs.store(group="schema", name="plant", node=PlantConf)
    cs.store(group="schema", name="controller", node=ControllerConf)
    cs.store(group="schema", name="algo", node=AlgoConf)
    cs.store(group="schema", name="reference", node=ReferenceConf)
    # conf/hydra/launcher/ray.yaml takes the place of hydra-ray-launcher's `ray` (the same keys),
    # and Hydra checks it against that schema of the same name, with a deprecation notice at each
    # composition (its "automatic schema matching", still there in Hydra 1.3)
    warnings.filterwarnings("ignore", message=r"\s*'hydra/launcher/ray' is validated against ConfigStore schema",
                            category=UserWarning)


def _choice(key: str, value: Any, choices: tuple[str, ...] | list[str]) -> None:
    if value not in choices:
        raise ValueError(f"{key} must be one of {list(choices)}, got {value!r}")


OBJECTIVES = ("nominal", "mean", "worst", "cvar")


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
                                h_max=float(sol.h_max), max_steps=int(sol.max_steps),
                                sampled_rtol=float(sol.sampled_rtol), method=str(sol.method),
                                explicit_rtol=float(sol.explicit_rtol))
    return eha.Scenario(plant=plant, reference=reference, disturbance=float(cfg.disturbance),
                        duration=float(cfg.duration), sample_time=float(cfg.sample_time), solver=solver,
                        load=build_load(cfg.load))


def build_load(load_cfg: DictConfig) -> eha.LoadProfile:
    """The :class:`eha.LoadProfile` of a ``load`` node."""
    return eha.LoadProfile(**OmegaConf.to_container(load_cfg, resolve=True))


def build_ensemble(node: DictConfig, key: str) -> eha.PlantEnsemble:
    """The :class:`eha.PlantEnsemble` of an ``ensemble`` or ``validation`` node; errors name ``key``."""
    _choice(f"{key}.method", node.method, eha.ensemble.SAMPLING_METHODS)
    if node.load is not None and len(node.load) != 2:
        raise ValueError(f"{key}.load must be [low, high] in N or null, got {list(node.load)}")
    try:
        return eha.PlantEnsemble(n_plants=int(node.n_plants), spread=dict(node.spread),
                                 load=None if node.load is None else tuple(node.load),
                                 seed=int(node.seed), method=str(node.method))
    except ValueError as exc:
        raise ValueError(str(exc).replace("ensemble.", f"{key}.", 1)) from None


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
                                   phi=float(c.phi), pressure_floor=float(c.pressure_floor),
                                   load_estimate_factor=float(c.load_estimate_factor),
                                   sample_time=None if c.sample_time is None else float(c.sample_time))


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


_FOLDER_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._=+-]*")


@functools.cache
def _type_hints(schema: type) -> dict[str, Any]:
    """``typing.get_type_hints`` of a schema, evaluated once: the annotations are strings
    (``from __future__ import annotations``), and evaluating them for every node of every job
    was a third of the planner's validation of a job."""
    return typing.get_type_hints(schema)


def unknown_keys(node: Any, schema: type = PipelineConf, prefix: str = "") -> list[str]:
    """Keys of a composed config that its schema does not declare (added with ``+key=...``).

    Dict-valued fields (bounds, spread, options) take any key; their entries are checked
    where they are used.
    """
    hints = _type_hints(schema)
    out = []
    for key in node.keys():
        key = str(key)
        if not prefix and key == "hydra":
            continue
        if key not in hints:
            out.append(f"{prefix}{key}")
            continue
        child = node._get_node(key)
        if isinstance(child, ValueNode) and not (child._is_missing() or child._is_interpolation()):
            continue  # a plain value: no keys below it, and reading it cannot fail
        value, hint = node[key], hints[key]
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        target = inner[0] if typing.get_origin(hint) is typing.Union and len(inner) == 1 else hint
        if dataclasses.is_dataclass(target) and isinstance(value, DictConfig):
            out += unknown_keys(value, target, f"{prefix}{key}.")
        elif typing.get_origin(target) is list and isinstance(value, ListConfig):
            (item,) = typing.get_args(target)
            if dataclasses.is_dataclass(item):
                for i, element in enumerate(value):
                    if isinstance(element, DictConfig):
                        out += unknown_keys(element, item, f"{prefix}{key}[{i}].")
    return out


def _valid_keys_of(path: str) -> list[str]:
    schema: Any = PipelineConf
    for part in [p for p in path.split(".")[:-1] if p]:
        hint = _type_hints(schema).get(part.split("[")[0])
        args = [a for a in typing.get_args(hint) if a is not type(None)] if hint else []
        schema = next((a for a in [hint, *args] if dataclasses.is_dataclass(a)), None)
        if schema is None:
            return []
    return sorted(_type_hints(schema))


def validate(cfg: DictConfig, *, command: str = "run") -> None:
    """Check every key, range and choice of a composed config; ValueError naming the key."""
    extra = unknown_keys(cfg)
    if extra:
        raise ValueError(f"{extra[0]} is not a config key (did you mean one of "
                         f"{_valid_keys_of(extra[0])}?); a '+' cannot add keys to this config")
    _integer_at_least("particles", cfg.particles, 1)
    _integer_at_least("iterations", cfg.iterations, 1)
    _integer_at_least("seed", cfg.seed, 0)
    name = str(cfg.name)
    if not _FOLDER_NAME.fullmatch(name) or name in (".", ".."):
        raise ValueError(f"name must be a plain folder name (letters, digits and ._=+-, not starting "
                         f"with '.' or '-'), got {cfg.name!r}")
    if command == "run" and cfg.gains is not None:
        raise ValueError("gains is only for `python -m pipeline evaluate`; `run` tunes the gains "
                         "(drop gains=..., or use evaluate 'gains=[c1,c2,Q,K]')")
    _validate_runner(cfg)
    scenario = build_scenario(cfg)
    controller = build_controller(cfg)
    eha.simulator.check_timing(scenario, controller)
    algo_options(cfg)
    fewest = min_particles(cfg.algo.name)
    if cfg.particles < fewest:
        raise ValueError(f"particles must be an integer >= {fewest} for algo {cfg.algo.name} "
                         f"(its library's smallest population), got {cfg.particles}")
    _choice("objective", cfg.objective, OBJECTIVES)
    if not (0.0 < float(cfg.cvar_level) < 1.0):
        raise ValueError(f"cvar_level must be in (0, 1) (the share of plants below the tail), got {cfg.cvar_level!r}")
    build_ensemble(cfg.ensemble, "ensemble")
    build_ensemble(cfg.validation, "validation")
    for i, stress in enumerate(cfg.validation.stress):
        stressed(scenario, controller, stress, f"validation.stress[{i}]")
    if command == "evaluate":
        if cfg.gains is None:
            raise ValueError(f"gains is required for evaluate: gains=[c1,c2,Q,K] for {controller.name}")
        gains = list(cfg.gains)
        if len(gains) != len(eha.GAIN_NAMES) or not all(math.isfinite(float(g)) for g in gains):
            raise ValueError(f"gains must be 4 finite numbers [c1,c2,Q,K], got {gains}")


ON_CONFLICT = ("refuse", "replace")


def _validate_runner(cfg: DictConfig) -> None:
    r = cfg.runner
    _choice("runner.on_conflict", r.on_conflict, ON_CONFLICT)
    _integer_at_least("runner.retries", r.retries, 0)
    if not float(r.lock_wait) >= 0:
        raise ValueError(f"runner.lock_wait must be >= 0 s, got {r.lock_wait!r}")
    if not float(r.max_job_hours) > 0:
        raise ValueError(f"runner.max_job_hours must be > 0, got {r.max_job_hours!r}")
    if r.max_memory_gb is not None and not float(r.max_memory_gb) > 0:
        raise ValueError(f"runner.max_memory_gb must be > 0 or null (available memory), got {r.max_memory_gb!r}")
    launcher = cfg.get("hydra", {}).get("launcher", {}) if "hydra" in cfg else {}
    if "n_jobs" in launcher:
        n_jobs = launcher.n_jobs
        if not (isinstance(n_jobs, int) and not isinstance(n_jobs, bool) and n_jobs != 0):
            raise ValueError(f"hydra.launcher.n_jobs must be an integer >= 1 (workers), or negative "
                             f"for all cores but |n|-1 (-1: every core), got {n_jobs!r}")


def stressed(scenario: eha.Scenario, controller: eha.SlidingModeController, stress: DictConfig,
             key: str = "stress") -> tuple[eha.Scenario, eha.SlidingModeController]:
    """The scenario and controller of a stress condition: the job's own, with the condition's
    non-null keys in place (``sample_time: 0`` is continuous control)."""
    changes: dict[str, Any] = {}
    if stress.sample_time is not None:
        changes["sample_time"] = None if float(stress.sample_time) == 0.0 else float(stress.sample_time)
    if stress.load_estimate_factor is not None:
        changes["load_estimate_factor"] = float(stress.load_estimate_factor)
    try:
        controller = dataclasses.replace(controller, **changes) if changes else controller
        if stress.load is not None:
            scenario = dataclasses.replace(scenario, load=build_load(stress.load))
        eha.simulator.check_timing(scenario, controller)
    except ValueError as exc:
        raise ValueError(f"{key}: {exc}") from None
    return scenario, controller


# Keys added after results were first published, with the value that reproduced them when they
# came (solver.method: its default, expm since 0.4.0, whose version changed every hash): at that
# value a key is left out of the hash, so adding a key keeps existing results' hashes.
_NEUTRAL = {("controller", "sample_time"): None, ("controller", "load_estimate_factor"): 1.0,
            ("solver", "sampled_rtol"): 1e-6, ("solver", "method"): "expm", ("solver", "explicit_rtol"): 1e-6,
            ("plant", "valve_flow"): "paper"}


def neutral_values() -> dict[str, Any]:
    """The dotted keys a job config leaves out at a value, with that value (what a config
    without the key ran with)."""
    return {"objective": "nominal", **{f"{section}.{key}": value for (section, key), value in _NEUTRAL.items()}}


#: Top-level keys that do not change a job's result: never part of :func:`job_config`.
_BOOKKEEPING = ("force", "gains", "name", "experiment", "budget", "validation", "runner")


def _resolved(cfg: DictConfig, key: str) -> Any:
    """``OmegaConf.to_container(cfg, resolve=True)[key]``, without converting the other keys.

    The same steps as OmegaConf's own ``to_container`` takes for each key (its child node,
    dereferenced, then converted whole if it is a container), so a MISSING value stays
    ``"???"`` and interpolations resolve against the whole config, as they do there.
    """
    node = cfg._get_node(key)
    assert isinstance(node, Node)
    node = node._dereference_node()
    if isinstance(node, Container):
        return OmegaConf.to_container(node, resolve=True)
    return node._value()


def job_config(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config that determines a job's result (no hydra, no bookkeeping keys).

    ``validation`` is left out (it scores the result, it does not change it), and so are the
    assumption axes at the values that reproduce the paper-literal runs: the nominal
    objective (then ``ensemble`` and ``cvar_level`` are unused), a constant load, continuous
    control, exact load knowledge.

    The bookkeeping keys and ``hydra`` are never converted at all: converting key by key
    costs about a quarter of a masked copy of the config converted whole (2 ms instead of
    7 ms, which a sweep's planner pays for every job), for the same dict.
    """
    return without_neutral_keys({str(key): _resolved(cfg, str(key)) for key in cfg.keys()
                                 if key != "hydra" and key not in _BOOKKEEPING})


def without_neutral_keys(container: dict[str, Any]) -> dict[str, Any]:
    """``container`` (a resolved job config, in place) less the assumption axes at the values
    that reproduce the paper-literal runs (see :func:`job_config`)."""
    if container.get("objective") == "nominal":
        for key in ("objective", "ensemble", "cvar_level"):
            container.pop(key, None)
    elif container.get("objective") != "cvar":
        container.pop("cvar_level", None)
    if (container.get("load") or {}).get("kind") == "constant":
        container.pop("load", None)
    for (section, key), neutral in _NEUTRAL.items():
        node = container.get(section)
        if isinstance(node, dict) and key in node and node[key] == neutral:
            node.pop(key)
    return container


def hash_job_config(config: dict[str, Any]) -> str:
    """SHA-256 of a :func:`job_config` dict plus the package version: equal hashes, equal results.

    For a caller that has the job config already (the planner keeps it for each job), so that
    it is not computed a second time for the hash.
    """
    payload = json.dumps({"config": config, "version": eha.__version__}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def config_hash(cfg: DictConfig) -> str:
    """SHA-256 of :func:`job_config` plus the package version: equal hashes, equal results."""
    return hash_job_config(job_config(cfg))
