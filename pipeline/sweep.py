"""Plan a run or sweep before Hydra launches it: expand, compose and validate every job.

Refusing a bad override here means no job starts and no folder is created; knowing every
job's folder and config hash up front gives the skip count and the progress of a sweep.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from .config import config_hash, register_schemas, validate
from .results import is_up_to_date, load_result

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
PLAN_ENV = "EHA_SWEEP_PLAN"
PLAN_FILE = ".sweep_plan.json"


class PlanError(ValueError):
    """A config or override that no job may start with."""


@dataclass(frozen=True)
class PlannedJob:
    overrides: tuple[str, ...]
    job_dir: Path
    config_hash: str
    up_to_date: bool


@dataclass(frozen=True)
class Plan:
    command: str
    multirun: bool
    jobs: tuple[PlannedJob, ...]
    root: Path

    @property
    def skipped(self) -> int:
        return sum(job.up_to_date for job in self.jobs)


def _compose(config_name: str, overrides: list[str]):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name, overrides=overrides, return_hydra_config=True)


def _expand(overrides: list[str]) -> list[list[str]]:
    """Every combination of the sweep overrides, as Hydra's basic sweeper forms them."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    axes = []
    for override in parsed:
        key = override.get_key_element()
        if override.is_sweep_override():
            axes.append([f"{key}={value}" for value in override.sweep_string_iterator()])
        else:
            axes.append([f"{key}={override.get_value_element_as_str()}"])
    return [list(combo) for combo in itertools.product(*axes)]


def plan(command: str, args: list[str]) -> Plan:
    """Compose and validate every job that ``python -m pipeline <command> <args>`` would run.

    Raises
    ------
    PlanError
        With a message naming the offending key or value and the valid choices.
    """
    register_schemas()
    config_name = "evaluate" if command == "evaluate" else "config"
    multirun = any(a in ("-m", "--multirun") for a in args)
    overrides = [a for a in args if not a.startswith("-")]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
        fixed = [o.input_line for o in parsed if not o.is_sweep_override()]
        base = _compose(config_name, fixed)
        multirun = multirun or str(base.hydra.mode) == "RunMode.MULTIRUN"
        if not multirun and len(fixed) != len(overrides):
            raise PlanError("sweep values (a,b or range()) need -m: python -m pipeline run -m ...")
        params = base.hydra.sweeper.get("params")
        sweep_params = OmegaConf.to_container(params, resolve=False) if params else {}
        preset = [f"{k}={v}" for k, v in sweep_params.items()] if multirun else []
        jobs = []
        for combo in _expand(preset + overrides) if multirun else [overrides]:
            cfg = _compose(config_name, combo)
            validate(cfg, command=command)
            if multirun:
                job_dir = Path(str(cfg.hydra.sweep.dir)) / str(cfg.hydra.sweep.subdir)
            else:
                job_dir = Path(str(cfg.hydra.run.dir))
            digest = config_hash(cfg)
            jobs.append(PlannedJob(tuple(combo), job_dir, digest,
                                   command == "run" and not cfg.force and is_up_to_date(job_dir, digest)))
    except PlanError:
        raise
    except Exception as exc:  # noqa: BLE001 - Hydra and OmegaConf errors become one clear message
        raise PlanError(_clean_message(exc)) from exc
    dirs = [job.job_dir for job in jobs]
    if len(set(dirs)) != len(dirs):
        raise PlanError("two jobs of this sweep would share a folder; vary a key that names the folder")
    root = Path(str(base.hydra.sweep.dir)) if multirun else jobs[0].job_dir.parent
    return Plan(command, multirun, tuple(jobs), root)


def _clean_message(exc: Exception) -> str:
    text = str(exc).strip()
    cause = exc.__cause__
    if cause is not None and str(cause).strip() and str(cause).strip() not in text:
        text = f"{text}\n{str(cause).strip()}"
    return text


def write_plan(p: Plan) -> Path:
    """Record the sweep's job folders for the jobs' progress lines; returns the file."""
    p.root.mkdir(parents=True, exist_ok=True)
    path = p.root / PLAN_FILE
    payload = {"started": time.time(), "jobs": [str(job.job_dir) for job in p.jobs]}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload))
    os.replace(tmp, path)
    return path


def progress_line() -> str | None:
    """'k/N jobs done, elapsed s' for the sweep this process belongs to, if any."""
    plan_path = os.environ.get(PLAN_ENV)
    if not plan_path:
        return None
    try:
        payload = json.loads(Path(plan_path).read_text())
    except (OSError, ValueError):
        return None
    jobs = payload["jobs"]
    done = sum(load_result(Path(d) / "result.json") is not None for d in jobs)
    return f"sweep progress: {done}/{len(jobs)} jobs done, elapsed {time.time() - payload['started']:.1f} s"


def summarise(p: Plan, elapsed: float) -> tuple[str, int]:
    """A closing summary of the sweep and the exit status (1 if any job failed or is missing)."""
    ok = failed = missing = 0
    failures = []
    for job in p.jobs:
        result = load_result(job.job_dir / "result.json")
        if result is None:
            missing += 1
            failures.append(f"  missing: {job.job_dir}")
        elif result["status"] != "ok":
            failed += 1
            failures.append(f"  failed: {job.job_dir}: {result.get('error')}")
        else:
            ok += 1
    lines = [f"{len(p.jobs)} jobs in {p.root}: {ok} ok ({p.skipped} skipped as up to date, "
             f"{ok - p.skipped if ok >= p.skipped else 0} computed), {failed} failed, {missing} missing; "
             f"elapsed {elapsed:.1f} s", *failures]
    return "\n".join(lines), int(failed + missing > 0)
