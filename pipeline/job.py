"""One tuning job: optimise a controller's gains, then record and save the best run."""

from __future__ import annotations

import dataclasses
import gc
import importlib
import logging
import math
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from omegaconf import DictConfig, OmegaConf

import eha
from eha.integrator import OK, STATUS_NAMES
from eha.optim import minimize

from .config import algo_options, build_controller, build_ensemble, build_scenario, hash_job_config, job_config
from . import isolation, limits
from .io import (Finisher, StorageError, atomic_path, atomic_write_json, clean_stale_temps, is_storage_error,
                 storage_message)
from .locks import FolderLock
from .objective import aggregate
from .recording import TRAJECTORY_SERIES, JobRecorder, live_url, read_recording, compile_thinning
from .results import (ARTEFACT_FORMAT, ARTEFACTS, UnreadableArtefact, artefact_format, file_record,
                      is_up_to_date, load_result, migrate_artefacts, write_trajectory)
from .stopwatch import Stopwatch
from .validation import STORE as VALIDATIONS, bound_limited, spec, validate_gains

log = logging.getLogger(__name__)


class AllDiverged(RuntimeError):
    """Every evaluated gain set diverged: there is no best run to report."""


def _base_result(cfg: DictConfig, controller: eha.SlidingModeController, digest: str,
                 config: dict[str, Any]) -> dict[str, Any]:
    """What a job's result records of its config: ``config`` (its :func:`job_config`) and its
    hash ``digest``."""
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
        "config": config,
        "scenario": {"duration": float(cfg.duration), "sample_time": float(cfg.sample_time),
                     "reference": cfg.reference.kind},
        "objective": _objective_record(cfg),
    }


def _objective_record(cfg: DictConfig) -> dict[str, Any]:
    return {"kind": str(cfg.objective),
            "level": float(cfg.cvar_level) if cfg.objective == "cvar" else None,
            "n_plants": int(cfg.ensemble.n_plants) if cfg.objective != "nominal" else None}


def _add_validation(result: dict[str, Any], cfg: DictConfig, scenario: eha.Scenario,
                    controller: eha.SlidingModeController, job_dir: Path) -> dict[str, Any]:
    """``result`` with its best gains' bound-limited list, validation and stress scores (read
    from the sweep's store of validations where another job scored the same gains)."""
    gains = np.array([result["best_gains"][g] for g in controller.gain_names])
    # force=true recomputes everything, the validations too
    validation, stress = validate_gains(cfg, scenario, controller, gains, job_dir.parent / VALIDATIONS,
                                        reuse=not cfg.force)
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


def _reuse(cfg: DictConfig, job_dir: Path, digest: str, scenario: eha.Scenario,
           controller: eha.SlidingModeController) -> dict[str, Any] | None:
    """The folder's result if it is a finished one of this config with intact artefacts
    (their sizes and checksums as recorded), brought up to date where only bookkeeping is
    missing and its artefacts rewritten in today's format if they are of an earlier one;
    None if the job must run."""
    if not is_up_to_date(job_dir, digest, checksum=True):
        return None
    result = load_result(job_dir / "result.json")
    assert result is not None
    log.info("up to date, skipped: %s", job_dir)
    changed = False
    if not _validation_is_current(result, cfg):
        # scored afresh (a result from before validation existed, or another validation
        # config); the tuning itself is kept
        result = _add_validation(result, cfg, scenario, controller, job_dir)
        if "objective" not in result:  # written before objectives existed: nominal
            result |= {"objective": _objective_record(cfg), "nominal_sse": result["best_sse"]}
        changed = True
    if artefact_format(result) < ARTEFACT_FORMAT:
        if changed:  # kept even if the artefacts cannot be converted
            atomic_write_json(job_dir / "result.json", result)
            log.info("bookkeeping updated: %s", job_dir / "result.json")
        migrated = _migrate(cfg, job_dir, result, controller)
        if migrated is None:  # the old artefacts do not read
            if "files" not in result:  # never checksummed: as before, recompute
                return None
            return result | {"skipped": True}
        return migrated | {"skipped": True}
    if "files" not in result:  # written before checksums existed: check that they read
        try:
            pq.read_metadata(job_dir / "trajectory.parquet")
            read_recording(job_dir / "recording.rrd")
        except Exception as exc:  # noqa: BLE001 - any unreadable artefact means: recompute
            log.warning("recomputing %s: an artefact does not read (%s)", job_dir, exc)
            return None
        result["files"] = {name: file_record(job_dir / name) for name in ARTEFACTS}
        changed = True
    if changed:
        atomic_write_json(job_dir / "result.json", result)
        log.info("bookkeeping updated: %s", job_dir / "result.json")
    return result | {"skipped": True}


def _migrate(cfg: DictConfig, job_dir: Path, result: dict[str, Any],
             controller: eha.SlidingModeController) -> dict[str, Any] | None:
    """Rewrite a skipped job's artefacts of an earlier format in today's (no recomputation:
    :func:`pipeline.results.migrate_artefacts`), in a forked child like a job's work, so that
    the worker never holds Rerun's threads when it forks the next job, and a crash converting
    one job ends that conversion only.

    Returns the migrated result; the result unchanged if the conversion failed (it stays
    valid in the old format, and is tried again on the next run); None if the old artefacts
    do not read.

    Raises
    ------
    pipeline.io.StorageError
        When the new files cannot be written for lack of space or permission.
    KeyboardInterrupt
        When interrupted (the old files are left as they were).
    """
    started = time.perf_counter()

    def work(send) -> int:
        try:
            migrate_artefacts(job_dir, result, gain_names=controller.gain_names,
                              bounds=controller.bounds_array())
        except UnreadableArtefact as exc:
            send({"kind": "unreadable", "message": str(exc)})
        except BaseException as exc:  # noqa: BLE001 - sorted by _fatal_exit
            if (status := _fatal_exit(exc, send, job_dir)) is not None:
                return status
            send({"kind": "failed", "message": f"{type(exc).__name__}: {exc}"})
        return 0

    outcome = isolation.run(work, isolate=bool(cfg.runner.isolate))
    _raise_fatal(outcome, job_dir, "interrupted converting the artefacts of")
    if (unreadable := outcome.last("unreadable")) is not None:
        log.warning("%s: an artefact does not read (%s)", job_dir, unreadable["message"])
        return None
    migrated = load_result(job_dir / "result.json")
    if (outcome.exit_code == 0 and outcome.last("failed") is None and migrated is not None
            and artefact_format(migrated) == ARTEFACT_FORMAT):
        log.info("artefacts rewritten in format %d in %.2f s: %s", ARTEFACT_FORMAT,
                 time.perf_counter() - started, job_dir)
        return migrated
    why = (outcome.last("failed") or {}).get("message") or (
        isolation.likely_cause(outcome.signal, outcome.max_rss_bytes) if outcome.signal
        else f"the conversion exited with status {outcome.exit_code}")
    log.warning("%s: artefacts kept in format %d, not converted: %s", job_dir,
                artefact_format(result), why)
    return result


def run_job(cfg: DictConfig, job_dir: str | Path) -> dict[str, Any]:
    """Tune, simulate the best gains and write result.json, trajectory.parquet, recording.rrd.

    A job whose folder already holds a valid result of the same config hash, with intact
    artefacts, is skipped (unless ``force``). The work runs in a forked child
    (``runner.isolate``), so a signal that ends it (the out-of-memory killer) ends this job
    only: it is retried ``runner.retries`` times, then recorded as failed with the signal.
    Any other failure is recorded as ``status: failed`` with what was done before it.

    Returns
    -------
    dict
        The result as written, with ``skipped`` True when nothing was recomputed.

    Raises
    ------
    pipeline.io.StorageError
        When the job folder cannot take the results (no space, read-only): the sweep
        should stop, as every further job would fail the same way.
    KeyboardInterrupt
        When the job was interrupted; nothing is recorded for it.
    pipeline.locks.FolderBusy
        When another process works in the same job folder.
    """
    job_dir = Path(job_dir)
    _watch_launcher()
    lock = FolderLock(job_dir, "job", wait=float(cfg.runner.lock_wait))
    try:
        lock.acquire()
    except OSError as exc:
        raise StorageError(f"cannot create or lock {job_dir}: {exc.strerror or exc}") from None
    try:
        return _run_locked(cfg, job_dir, lock)
    finally:
        lock.release()


def _run_locked(cfg: DictConfig, job_dir: Path, lock: FolderLock) -> dict[str, Any]:
    removed = clean_stale_temps(job_dir)
    if removed:
        log.info("removed %d stale temporary file(s) of an interrupted run: %s", len(removed),
                 ", ".join(p.name for p in removed))
    scenario = build_scenario(cfg)
    controller = build_controller(cfg)
    config = job_config(cfg)  # once: the hash is of this dict, and the result records it
    digest = hash_job_config(config)
    if not cfg.force:
        reused = _reuse(cfg, job_dir, digest, scenario, controller)
        if reused is not None:
            return reused
    need, free = limits.estimate(cfg).disk_bytes, limits.free_disk(job_dir)
    if free is not None and free < need:
        raise StorageError(f"no space left for a job in {job_dir}: {free / 2**20:.1f} MiB free, "
                           f"a job writes about {need / 2**20:.1f} MiB")
    return _run_attempts(cfg, job_dir, digest, config, scenario, controller, lock)


def _fatal_exit(exc: BaseException, send, job_dir: Path) -> int | None:
    """In a job's child: the exit status that ends it for an interrupt or a storage error
    (the message sent for the latter); a BaseException that is neither propagates; None
    for an ordinary failure, which the caller records."""
    if _interrupted(exc):
        return isolation.EXIT_INTERRUPTED
    if is_storage_error(exc):
        send({"kind": "storage", "message": storage_message(exc, job_dir)})
        return isolation.EXIT_STORAGE
    if not isinstance(exc, Exception):
        raise exc
    return None


def _raise_fatal(outcome: isolation.ChildOutcome, job_dir: Path, interrupted: str) -> None:
    """Raise in the parent what :func:`_fatal_exit` ended the child with."""
    if outcome.exit_code == isolation.EXIT_STORAGE:
        raise StorageError((outcome.last("storage") or {}).get("message", f"cannot write in {job_dir}"))
    if outcome.exit_code == isolation.EXIT_INTERRUPTED:
        raise KeyboardInterrupt(f"{interrupted} {job_dir}")


def _run_attempts(cfg: DictConfig, job_dir: Path, digest: str, config: dict[str, Any],
                  scenario: eha.Scenario, controller: eha.SlidingModeController, lock: FolderLock) -> dict[str, Any]:
    isolate = bool(cfg.runner.isolate) and isolation.fork_available()
    if isolate:
        _import_first_use_modules(str(cfg.algo.name))
        _warm_kernels(scenario, controller)
    _freeze_heap()
    logging_setup = _job_logging() if isolate else None
    retries = int(cfg.runner.retries)
    started = time.perf_counter()
    killed: list[str] = []
    for attempt in range(1, retries + 2):
        work = _Work(cfg, job_dir, digest, config, scenario, controller, attempt, started, killed, logging_setup)
        # in this worker's reused child (a signal still ends that job only), replaced once
        # the worker holds kernels the child was forked without
        outcome = isolation.run(work, isolate=isolate, reuse=True, generation=frozenset(_warm),
                                on_start=lambda pid: lock.describe(job_pid=pid))
        last = outcome.last(isolation.PROGRESS) or {}
        _raise_fatal(outcome, job_dir, "job interrupted:")
        if outcome.exit_code == 0:
            result = load_result(job_dir / "result.json")
            if result is not None and result.get("config_hash") == digest:
                return result | {"skipped": False}
            reason = "the job process ended without writing its result"
        elif outcome.signal is not None:
            reason = isolation.likely_cause(outcome.signal, outcome.max_rss_bytes)
            killed.append(f"attempt {attempt}: {reason}")
            if attempt <= retries:
                log.warning("%s: %s; retrying (%d of %d retries)", job_dir, reason, attempt, retries)
                continue
        else:
            reason = f"the job process exited with status {outcome.exit_code}"
        result = _base_result(cfg, controller, digest, config) | _failure(
            f"{'Killed' if outcome.signal else 'JobProcessError'}: {reason}", last)
        result |= {"attempts": attempt, "signal": outcome.signal_name,
                   "peak_memory_bytes": outcome.max_rss_bytes or None,
                   "wall_time_s": time.perf_counter() - started, "finished_at": time.time()}
        if killed:
            result["attempt_errors"] = killed
        _write_failed(job_dir, result)
        return result | {"skipped": False}
    raise AssertionError("unreachable")


@dataclasses.dataclass
class _Work:
    """An attempt at a job, as its child runs it (``work(send)``): an object of this module,
    so that it is pickled to a reused child by pickle's own code (a closure needs cloudpickle's,
    at twice the cost for the job's config)."""

    cfg: DictConfig
    job_dir: Path
    digest: str
    config: dict[str, Any]
    scenario: eha.Scenario
    controller: eha.SlidingModeController
    attempt: int
    started: float
    earlier: list[str]
    logging_setup: tuple[dict[str, Any], Any] | None

    def __call__(self, send) -> int:
        _configure_logging(self.logging_setup)
        return _compute(self.cfg, self.job_dir, self.digest, self.config, self.scenario, self.controller, send,
                        self.attempt, self.started, self.earlier)


def _failure(error: str, progress: dict[str, Any]) -> dict[str, Any]:
    """The keys of a failed result: the error and what was done before it."""
    return {"status": "failed", "error": error, "best_gains": None, "best_sse": None, "metrics": None,
            "history": list(progress.get("history", [])), "evaluations": int(progress.get("nfev", 0)),
            "diverged_evaluations": int(progress.get("diverged", 0)),
            "solver_status": dict(progress.get("solver_status", {}))}


def _write_failed(job_dir: Path, result: dict[str, Any]) -> None:
    """Write a failed result and drop the artefacts a previous run left beside it."""
    atomic_write_json(job_dir / "result.json", result)
    for name in ARTEFACTS:
        (job_dir / name).unlink(missing_ok=True)
    log.info("failed: %s", job_dir / "result.json")


class _Progress:
    """What a job has done so far: evaluations, their solver outcomes, the best-so-far
    history. Sent to the parent after each iteration, so a killed job's record keeps it."""

    def __init__(self, send) -> None:
        self.send = send
        self.nfev = 0
        self.diverged = 0
        self.solver_status: dict[str, int] = {}
        self.history: list[float] = []

    def count(self, status: np.ndarray, cost: np.ndarray) -> None:
        # the integrator's codes are small and non-negative: a bincount, not np.unique's sort
        for code in np.flatnonzero(counts := np.bincount(status.reshape(-1))):
            name = STATUS_NAMES.get(int(code), f"status {int(code)}")
            self.solver_status[name] = self.solver_status.get(name, 0) + int(counts[code])
        failed = ~np.isfinite(cost)
        if not failed.any():
            return
        nonfinite = int(np.count_nonzero(failed & np.all(status.reshape(cost.size, -1) == OK, axis=1)))
        if nonfinite:
            self.solver_status["non-finite cost"] = self.solver_status.get("non-finite cost", 0) + nonfinite
        self.diverged += int(np.count_nonzero(failed))

    def iteration(self, nfev: int, best: float) -> None:
        self.nfev = nfev
        self.history.append(float(best))
        self.send({"kind": isolation.PROGRESS, **self.record()})

    def record(self) -> dict[str, Any]:
        return {"nfev": self.nfev, "diverged": self.diverged, "solver_status": self.solver_status,
                "history": [v if math.isfinite(v) else None for v in self.history]}


def _compute(cfg: DictConfig, job_dir: Path, digest: str, config: dict[str, Any],
             scenario: eha.Scenario, controller: eha.SlidingModeController, send, attempt: int,
             started: float, earlier: list[str]) -> int:
    """The job's work (in the forked child): tune, score, write. Returns the exit status.

    ``earlier`` holds why earlier attempts ended (recorded as ``attempt_errors``)."""
    progress = _Progress(send)
    clock = Stopwatch()
    result = _base_result(cfg, controller, digest, config)
    if earlier:
        result["attempt_errors"] = list(earlier)
    # the artefacts reach the disk and their names while the best gains are validated
    finish = Finisher()
    try:
        with finish:
            result |= _tune(cfg, scenario, controller, job_dir, progress, clock, result, finish)
            with clock.section("validation"):
                result = _add_validation(result, cfg, scenario, controller, job_dir)
            with clock.section("checksums"):
                finish.wait()
                result["files"] = {name: file_record(job_dir / name) for name in ARTEFACTS}
        wall_time = time.perf_counter() - started
        result |= {"status": "ok", "error": None, "attempts": attempt, "solver_status": progress.solver_status,
                   "wall_time_s": wall_time, "timings_s": clock.breakdown(wall_time), "finished_at": time.time()}
        # result.json last: a folder counts as done only once it carries this config's hash
        atomic_write_json(job_dir / "result.json", result)
        log.info("ok: %s", job_dir / "result.json")
        return 0
    except BaseException as exc:  # noqa: BLE001 - sorted by _fatal_exit; the sweep goes on
        if (status := _fatal_exit(exc, send, job_dir)) is not None:
            return status
        if isinstance(exc, AllDiverged):
            log.error("job failed: %s", exc)
        else:
            log.exception("job failed")
        result |= _failure(f"{type(exc).__name__}: {exc}", progress.record())
        result |= {"attempts": attempt, "wall_time_s": time.perf_counter() - started, "finished_at": time.time()}
        try:
            _write_failed(job_dir, result)
        except OSError as write_exc:
            send({"kind": "storage", "message": storage_message(write_exc, job_dir)})
            return isolation.EXIT_STORAGE
        return 0


def _interrupted(exc: BaseException) -> bool:
    """A Ctrl-C, also when it surfaced inside a compiled kernel as a SystemError."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


#: What a job's work imports on first use, beyond ``scipy.stats`` (the validation plants'
#: Latin hypercube, every job): the baselines' libraries, by ``algo.name``.
FIRST_USE_IMPORTS: dict[str, tuple[str, ...]] = {"de": ("scipy.optimize",), "cmaes": ("cmaes",)}


def _import_first_use_modules(algo: str | None) -> None:
    """Import, before forking, the modules the job's work imports lazily (``scipy.stats``
    takes about 1 s, so the CLI and ``import eha.optim`` do without it): once per worker,
    not once in every job's child. ``algo`` None: only those every job needs."""
    for name in ("scipy.stats", *FIRST_USE_IMPORTS.get(algo, ())):
        importlib.import_module(name)


_warm: set[tuple[bool, str]] = set()


def _warm_kernels(scenario: eha.Scenario, controller: eha.SlidingModeController) -> None:
    """Load the compiled kernels in this process before forking, so that every job's child
    shares them instead of loading them again (best effort: a failure here is the job's)."""
    key = (controller.sample_time is None, controller.name)
    if key in _warm:
        return
    _warm.add(key)
    try:
        short = dataclasses.replace(scenario, duration=2 * scenario.sample_time,
                                    load=eha.LoadProfile())
        mid = controller.bounds_array().mean(axis=1)
        eha.sse_batch(short, controller, mid[None, :])
        eha.simulate(short, controller, mid)
        compile_thinning()
    except Exception:  # noqa: BLE001 - the job itself will report it
        pass


def _job_logging() -> tuple[dict[str, Any], Any] | None:
    """The logging Hydra set up for this job in this process (``hydra.job_logging`` resolved,
    so the log file is the job's, and ``hydra.verbose``); None outside a Hydra job."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized() or HydraConfig.get().job_logging is None:
        return None
    hydra = HydraConfig.get()
    verbose = hydra.verbose if isinstance(hydra.verbose, (bool, str)) else list(hydra.verbose)
    return OmegaConf.to_container(hydra.job_logging, resolve=True), verbose


def _configure_logging(setup: tuple[dict[str, Any], Any] | None) -> None:
    """In a job's (reused) child: the job's logging, as Hydra configured it for the job.

    ``hydra.core.utils.configure_log`` from the resolved dict it would convert the config to
    (Hydra's own configurator, its target checks included): converting the dict to a config
    and back took 2 ms of the job's 2.5.
    """
    if setup is None:
        return
    from hydra._internal.logging_config import configure_logging

    conf, verbose = setup
    if conf["root"] is not None:
        configure_logging(conf)
    if verbose is True:
        logging.getLogger().setLevel(logging.DEBUG)
    elif verbose is not False:
        for name in [verbose] if isinstance(verbose, str) else verbose:
            logging.getLogger(name).setLevel(logging.DEBUG)


_frozen = False


def _freeze_heap() -> None:
    """Once per process, after the first job's imports and kernels: move every object the
    garbage collector tracks to its permanent generation (:func:`gc.freeze`).

    A full collection of a worker's heap (numba, Hydra, pandas, Rerun: about 180,000 tracked
    objects) takes 0.12-0.23 s, and the configs each job composes trigger one every few jobs; frozen,
    the modules are not traversed again, in the worker nor in the jobs it forks (whose
    collections no longer write to every object's header, the pages they share with it).
    Once only: what later jobs allocate stays collectable.
    """
    global _frozen
    if not _frozen:
        _frozen = True
        gc.collect()
        gc.freeze()


_watching = False


def _watch_launcher() -> None:
    """In a sweep's worker process, end with the launching process (a killed launcher must
    not leave its workers running on). Not on another machine than the launcher's (a Ray
    node), where Ray ends the workers of a driver that is gone."""
    global _watching
    launcher = os.environ.get(isolation.LAUNCHER_PID_ENV)
    if (_watching or not launcher or int(launcher) == os.getpid() or not isolation.fork_available()
            or not isolation.launcher_is_local()):
        return
    _watching = True
    isolation.watch_parent(os.getppid())


def _tune(cfg: DictConfig, scenario: eha.Scenario, controller: eha.SlidingModeController,
          job_dir: Path, done: _Progress, clock: Stopwatch, base: Mapping[str, Any],
          finish: Finisher) -> dict[str, Any]:
    algo, iterations = cfg.algo.name, int(cfg.iterations)
    population = bool(cfg.record_population)  # read once, not at each iteration
    options = algo_options(cfg)
    if cfg.objective == "nominal":
        def objective(gains: np.ndarray) -> np.ndarray:
            with clock.section("simulation"):
                batch = eha.sse_batch(scenario, controller, gains)
            done.count(batch.status, batch.sse)
            return batch.sse
    else:
        # the same plants for every controller, algorithm and seed (common random numbers)
        members = build_ensemble(cfg.ensemble, "ensemble").draw(scenario.plant, scenario.disturbance)
        how, level = str(cfg.objective), float(cfg.cvar_level)

        def objective(gains: np.ndarray) -> np.ndarray:
            with clock.section("simulation"):
                batch = eha.sse_ensemble(scenario, controller, gains, members)
            cost = aggregate(batch.sse, how, level)
            done.count(batch.status, cost)
            return cost

    # the job's identity inside its recording (its document and properties)
    identity = {"name": job_dir.name} | {key: base[key] for key in (
        "controller", "algo", "variant", "particles", "iterations", "disturbance", "seed", "version",
        "config_hash", "config")}
    with clock.section("recording"):
        recorder = JobRecorder(job_dir / "recording.rrd", recording_name=job_dir.name,
                               gain_names=controller.gain_names, bounds=controller.bounds_array(), job=identity,
                               u_max=scenario.plant.u_max, live=live_url(), finish=finish)
    with recorder:

        def progress(state) -> None:
            with clock.section("recording"):
                recorder.log_iteration(state.iteration, state.positions, state.costs, state.best_cost,
                                       population=population)
            done.iteration(state.nfev, state.best_cost)
            log.info("%s %s iteration %d/%d: best SSE %.6g, diverged so far %d/%d",
                     controller.name, algo, state.iteration, iterations, state.best_cost,
                     done.diverged, state.nfev)

        with clock.section("optimiser"):
            opt = minimize(objective, controller.bounds_array(), algo, particles=int(cfg.particles),
                           iterations=iterations, rng=int(cfg.seed), variant=cfg.algo.variant,
                           callback=progress, **options)
        if not np.isfinite(opt.fun):
            raise AllDiverged(_all_failed_message(cfg, opt.nfev, done.solver_status))
        with clock.section("simulation"):
            traj = eha.simulate(scenario, controller, opt.x)
        metrics = eha.compute_metrics(traj, scenario.plant.u_max)
        best_gains = dict(zip(controller.gain_names, map(float, opt.x)))
        with clock.section("recording"):
            recorder.log_trajectory({name: getattr(traj, name) for name in ("t", *TRAJECTORY_SERIES)})
            recorder.log_result(best_gains=best_gains, best_sse=float(opt.fun),
                                nominal_sse=float(traj.sse) if traj.status == "ok" else None, metrics=metrics,
                                evaluations=int(opt.nfev), diverged=done.diverged,
                                bound_limited=bound_limited(best_gains, controller.bounds))
        with clock.section("trajectory_file"), atomic_path(job_dir / "trajectory.parquet", finish=finish) as tmp:
            write_trajectory(traj.to_pandas(), tmp)
        with clock.section("recording"):
            recorder.close()

    return {
        "options": options,
        "best_gains": best_gains,
        "best_sse": float(opt.fun),
        "nominal_sse": float(traj.sse) if traj.status == "ok" else None,
        "metrics": metrics,
        "history": [float(v) for v in opt.history],
        "evaluations": int(opt.nfev),
        "diverged_evaluations": done.diverged,
        "message": opt.message,
        "artefact_format": ARTEFACT_FORMAT,
        **({} if cfg.objective == "nominal" else {"ensemble_digest": members.digest()}),
    }


def _all_failed_message(cfg: DictConfig, nfev: int, solver_status: dict[str, int]) -> str:
    failed = {k: v for k, v in solver_status.items() if k != "ok"}
    parts = ", ".join(f"{k} {v}" for k, v in sorted(failed.items(), key=lambda kv: -kv[1]))
    hint = ""
    if failed and max(failed, key=failed.get) == "step limit":
        hint = f"; the integrator ran out of steps: raise solver.max_steps (now {cfg.solver.max_steps})"
    return f"all {nfev} evaluations failed ({parts or 'no outcome'}); no stable gain set found{hint}"
