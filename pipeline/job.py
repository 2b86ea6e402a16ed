"""One tuning job: optimise a controller's gains, then record and save the best run."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

import eha
from eha.optim import minimize

from .config import algo_options, build_controller, build_ensemble, build_scenario, config_hash, job_config
from .io import atomic_path, atomic_write_json
from .objective import aggregate
from .recording import JobRecorder
from .results import is_up_to_date, load_result
from .validation import bound_limited, spec, validate_gains

log = logging.getLogger(__name__)


class AllDiverged(RuntimeError):
    """Every evaluated gain set diverged: there is no best run to report."""


def clean_stale_temps(job_dir: Path) -> list[Path]:
    """Remove the ``.<name>.*.tmp`` files that :func:`pipeline.io.atomic_path` leaves behind
    when a job is killed mid-write; returns what was removed."""
    removed = []
    for path in sorted(job_dir.glob(".*.tmp")):
        if path.is_file():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def _base_result(cfg: DictConfig, controller: eha.SlidingModeController, digest: str) -> dict[str, Any]:
    return {
        "controller": controller.name,
        "algo": cfg.algo.name,
        "variant": cfg.algo.variant,
        "particles": int(cfg.particles),
        "iterations": int(cfg.iterations),
        "disturbance": float(cfg.disturbance),
        "seed": int(cfg.seed),
        "bounds": {g: list(b) for g, b in controller.bounds.items()},
        "gain_names": list(controller.gain_names),
        "version": eha.__version__,
        "config_hash": digest,
        "config": job_config(cfg),
        "scenario": {"duration": float(cfg.duration), "sample_time": float(cfg.sample_time),
                     "reference": cfg.reference.kind},
        "objective": _objective_record(cfg),
    }


def _objective_record(cfg: DictConfig) -> dict[str, Any]:
    return {"kind": str(cfg.objective),
            "level": float(cfg.cvar_level) if cfg.objective == "cvar" else None,
            "n_plants": int(cfg.ensemble.n_plants) if cfg.objective != "nominal" else None}


def _add_validation(result: dict[str, Any], cfg: DictConfig, scenario: eha.Scenario,
                    controller: eha.SlidingModeController) -> dict[str, Any]:
    """``result`` with its best gains' bound-limited list, validation and stress scores."""
    gains = np.array([result["best_gains"][g] for g in controller.gain_names])
    validation, stress = validate_gains(cfg, scenario, controller, gains)
    out = result | {"bound_limited": bound_limited(result["best_gains"], result["bounds"]),
                    "validation": validation}
    if stress:
        out["stress"] = stress
    else:
        out.pop("stress", None)
    return out


def _validation_is_current(result: dict[str, Any], cfg: DictConfig) -> bool:
    v = result.get("validation")
    return isinstance(v, dict) and v.get("spec") == spec(cfg) and "bound_limited" in result


def run_job(cfg: DictConfig, job_dir: str | Path) -> dict[str, Any]:
    """Tune, simulate the best gains and write result.json, trajectory.parquet, recording.rrd.

    A job whose folder already holds a valid result of the same config hash is skipped
    (unless ``force``). Any failure is recorded as ``status: failed`` with its reason instead
    of propagating, so the rest of a sweep goes on.

    Returns
    -------
    dict
        The result as written, with ``skipped`` True when nothing was recomputed.
    """
    job_dir = Path(job_dir)
    job_dir.mkdir(parents=True, exist_ok=True)
    removed = clean_stale_temps(job_dir)
    if removed:
        log.info("removed %d stale temporary file(s) of an interrupted run: %s", len(removed),
                 ", ".join(p.name for p in removed))
    scenario = build_scenario(cfg)
    controller = build_controller(cfg)
    digest = config_hash(cfg)
    if not cfg.force and is_up_to_date(job_dir, digest):
        log.info("up to date, skipped: %s", job_dir)
        result = load_result(job_dir / "result.json")
        assert result is not None
        if not _validation_is_current(result, cfg):
            # scored afresh (a result from before validation existed, or another validation
            # config); the tuning itself is kept
            result = _add_validation(result, cfg, scenario, controller)
            if "objective" not in result:  # written before objectives existed: nominal
                result |= {"objective": _objective_record(cfg), "nominal_sse": result["best_sse"]}
            atomic_write_json(job_dir / "result.json", result)
            log.info("validation updated: %s", job_dir / "result.json")
        return result | {"skipped": True}

    # An old result stays until the new one replaces it: nothing computed is lost if this run
    # is killed. result.json is written last, and a folder counts as done only when its
    # result.json carries this config's hash, so a half-replaced folder is recomputed.
    result = _base_result(cfg, controller, digest)
    started = time.perf_counter()
    try:
        result |= _tune(cfg, scenario, controller, job_dir)
        result = _add_validation(result, cfg, scenario, controller)
        result["status"], result["error"] = "ok", None
    except (Exception, MemoryError) as exc:  # noqa: BLE001 - recorded, the sweep goes on
        if isinstance(exc, AllDiverged):
            log.error("job failed: %s", exc)
        else:
            log.exception("job failed")
        result |= {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                   "best_gains": None, "best_sse": None, "metrics": None,
                   "history": result.get("history", []), "evaluations": 0, "diverged_evaluations": 0}
    result["wall_time_s"] = time.perf_counter() - started
    atomic_write_json(job_dir / "result.json", result)
    log.info("%s: %s", result["status"], job_dir / "result.json")
    return result | {"skipped": False}


def _tune(cfg: DictConfig, scenario: eha.Scenario, controller: eha.SlidingModeController,
          job_dir: Path) -> dict[str, Any]:
    algo, iterations = cfg.algo.name, int(cfg.iterations)
    options = algo_options(cfg)
    counts = {"diverged": 0}
    if cfg.objective == "nominal":
        def objective(gains: np.ndarray) -> np.ndarray:
            batch = eha.sse_batch(scenario, controller, gains)
            counts["diverged"] += int(batch.diverged.sum())
            return batch.sse
    else:
        # the same plants for every controller, algorithm and seed (common random numbers)
        members = build_ensemble(cfg.ensemble, "ensemble").draw(scenario.plant, scenario.disturbance)

        def objective(gains: np.ndarray) -> np.ndarray:
            batch = eha.sse_ensemble(scenario, controller, gains, members)
            cost = aggregate(batch.sse, str(cfg.objective), float(cfg.cvar_level))
            counts["diverged"] += int(np.sum(~np.isfinite(cost)))
            return cost

    with JobRecorder(job_dir / "recording.rrd", recording_name=job_dir.name,
                     gain_names=controller.gain_names, bounds=controller.bounds_array()) as recorder:

        def progress(state) -> None:
            recorder.log_iteration(state.iteration, state.positions, state.costs, state.best_cost,
                                   population=bool(cfg.record_population))
            log.info("%s %s iteration %d/%d: best SSE %.6g, diverged so far %d/%d",
                     controller.name, algo, state.iteration, iterations, state.best_cost,
                     counts["diverged"], state.nfev)

        opt = minimize(objective, controller.bounds_array(), algo, particles=int(cfg.particles),
                       iterations=iterations, rng=int(cfg.seed), variant=cfg.algo.variant,
                       callback=progress, **options)
        if not np.isfinite(opt.fun):
            raise AllDiverged(f"all {opt.nfev} evaluations diverged; no stable gain set found")
        traj = eha.simulate(scenario, controller, opt.x)
        recorder.log_trajectory({name: getattr(traj, name) for name in ("t", "r", "x1", "e", "x2", "x3", "u", "S")})
        with atomic_path(job_dir / "trajectory.parquet") as tmp:
            traj.to_pandas().to_parquet(tmp, index=False)

    metrics = eha.compute_metrics(traj, scenario.plant.u_max)
    return {
        "options": options,
        "best_gains": dict(zip(controller.gain_names, map(float, opt.x))),
        "best_sse": float(opt.fun),
        "nominal_sse": float(traj.sse) if traj.status == "ok" else None,
        "metrics": metrics,
        "history": [float(v) for v in opt.history],
        "evaluations": int(opt.nfev),
        "diverged_evaluations": counts["diverged"],
        "message": opt.message,
        **({} if cfg.objective == "nominal" else {"ensemble_digest": members.digest()}),
    }
