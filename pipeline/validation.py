"""Scoring a job's best gains on a held-out ensemble, and telling bound-limited gains.

The validation ensemble (``validation`` config: by default 32 plants, loads 0 to 15 kN, every
uncertain parameter within +-20 %, its own seed) is never the tuning ensemble, so its numbers
say how a tuned controller generalises. Stress conditions score the same gains on the same
plants under another sample time, load knowledge or load profile.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

import eha

from .config import build_ensemble, stressed
from .io import atomic_write_json

log = logging.getLogger(__name__)

#: The folder, beside a sweep's job folders, of the validations its jobs computed, by key
#: (:func:`validate_gains`): jobs whose best gains are the same (GSA's best is often the one of
#: its first iterations, for every iteration count) score them once.
STORE = ".validations"

#: A gain within this fraction of its box's width from a bound is bound-limited.
BOUND_MARGIN = 1e-3


def bound_limited(gains: dict[str, float], bounds: dict[str, tuple[float, float]] | dict[str, list[float]]) -> list[str]:
    """Names of the gains that lie within :data:`BOUND_MARGIN` of the box width from a bound."""
    out = []
    for name, value in gains.items():
        low, high = (float(b) for b in bounds[name])
        margin = BOUND_MARGIN * (high - low)
        if value - low <= margin or high - value <= margin:
            out.append(name)
    return out


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def score(scenario: eha.Scenario, controller: eha.SlidingModeController, gains: np.ndarray,
          ensemble: eha.Ensemble) -> dict[str, Any]:
    """Statistics of one gain set over the ensemble's plants (the controller keeps the nominal
    model): SSE median, 90th percentile and worst (cm^2; an unstable plant counts as inf, a
    statistic that is inf is stored as null), the unstable fraction and the median
    chattering index of the stable plants (V/s)."""
    nominal = replace(scenario, model_plant=scenario.controller_model)
    sse = np.empty(len(ensemble))
    chattering = []
    for j, (plant, load) in enumerate(zip(ensemble.plants, ensemble.loads, strict=True)):
        traj = eha.simulate(replace(nominal, plant=plant, disturbance=float(load)), controller, gains)
        sse[j] = traj.sse if traj.status == "ok" else math.inf
        if traj.status == "ok":
            chattering.append(eha.compute_metrics(traj, plant.u_max)["chattering"])
    return {
        "n_plants": len(ensemble),
        "median_sse": _finite_or_none(float(np.median(sse))),
        "p90_sse": _finite_or_none(float(np.percentile(sse, 90, method="inverted_cdf"))),
        "worst_sse": _finite_or_none(float(np.max(sse))),
        "unstable_fraction": float(np.mean(~np.isfinite(sse))),
        "chattering": float(np.median(chattering)) if chattering else None,
    }


def spec(cfg: DictConfig) -> dict[str, Any]:
    """What a validation depends on besides the job's result (stored, to tell a stale one)."""
    node = OmegaConf.to_container(cfg.validation, resolve=True)
    assert isinstance(node, dict)
    return {"ensemble": {k: v for k, v in node.items() if k != "stress"}, "stress": node.get("stress") or [],
            "version": eha.__version__}


def validate_gains(cfg: DictConfig, scenario: eha.Scenario, controller: eha.SlidingModeController,
                   gains: np.ndarray, store: Path | None = None,
                   reuse: bool = True) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The ``validation`` object of result.json and the ``stress`` list (empty if none).

    With a ``store`` folder (a sweep's :data:`STORE`), a validation of the same gains,
    scenario, controller, plants and stress conditions that another job stored there is read
    instead of computed (unless not ``reuse``: ``force=true``), and one computed is stored:
    the same numbers either way.
    """
    members = build_ensemble(cfg.validation, "validation").draw(scenario.plant, scenario.disturbance)
    key = _key(cfg, scenario, controller, gains, members)
    if store is not None and reuse and (stored := _read(store / f"{key}.json")) is not None:
        log.info("validation read from the sweep's store: %s", store / f"{key}.json")
        return stored
    validation = score(scenario, controller, gains, members) | {"spec": spec(cfg), "digest": members.digest()}
    stress = []
    for i, condition in enumerate(cfg.validation.stress):
        sc, ctrl = stressed(scenario, controller, condition, f"validation.stress[{i}]")
        conditions = {k: v for k, v in OmegaConf.to_container(condition, resolve=True).items()
                      if k != "label" and v is not None}
        stress.append({"label": str(condition.label), "conditions": conditions} | score(sc, ctrl, gains, members))
    if store is not None:
        try:
            store.mkdir(exist_ok=True)
            atomic_write_json(store / f"{key}.json", {"key": key, "validation": validation, "stress": stress})
        except OSError:  # a store that cannot be written only costs the next job the simulations
            pass
    return validation, stress


def _key(cfg: DictConfig, scenario: eha.Scenario, controller: eha.SlidingModeController, gains: np.ndarray,
         members: eha.Ensemble) -> str:
    """SHA-256 of everything a validation's numbers depend on: the package version, the
    scenario and the controller (their dataclasses' reprs hold every field, floats exactly),
    the gains (exactly), the plants (their digest) and the validation config."""
    payload = {"version": eha.__version__, "scenario": repr(scenario), "controller": repr(controller),
               "gains": [float(g).hex() for g in gains], "plants": members.digest(),
               "validation": OmegaConf.to_container(cfg.validation, resolve=True)}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _read(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]] | None:
    """A stored validation and stress list, or None (none stored, or unreadable: computed again)."""
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
        return stored["validation"], stored["stress"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
