"""Plan a run or sweep before Hydra launches it: expand, compose and validate every job.

Refusing a bad override here means no job starts and no folder is created; knowing every
job's folder and config hash up front gives the skip count and the progress of a sweep.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import importlib.util
import json
import os
import pickle
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from hydra import compose, initialize_config_dir
from hydra._internal.config_loader_impl import ConfigLoaderImpl, get_overrides_dirname
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override, OverrideType
from omegaconf import DictConfig, OmegaConf, ValueNode, open_dict, read_write
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException, ValidationError

from . import limits
from .config import hash_job_config, job_config, neutral_values, register_schemas, validate
from .io import atomic_write_text
from .results import is_up_to_date, load_result

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
PLAN_ENV = "EHA_SWEEP_PLAN"
PLAN_FILE = ".sweep_plan.json"
#: The sweep's own jobs, written into its folder: what tables, figures and the report count.
MANIFEST_FILE = "sweep.json"


class PlanError(ValueError):
    """A config or override that no job may start with."""


@dataclass(frozen=True)
class PlannedJob:
    overrides: tuple[str, ...]
    job_dir: Path
    config_hash: str
    up_to_date: bool
    config: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    force: bool = False
    replace_other_config: bool = False  # runner.on_conflict=replace


@dataclass(frozen=True)
class Plan:
    command: str
    multirun: bool
    jobs: tuple[PlannedJob, ...]
    root: Path
    lock_wait: float = 0.0  # runner.lock_wait, s
    retries: int = 1  # runner.retries: relaunches after a worker process died
    disk_bytes: int = 0  # the most one job writes (estimated), bytes
    #: The planner's compositions of the jobs' group choices, pickled, by their file name in a
    #: launch's shared folder (:func:`composition_file`): the workers take them from there.
    compositions: Mapping[str, bytes] = field(default_factory=dict, compare=False, repr=False)

    @property
    def skipped(self) -> int:
        return sum(job.up_to_date for job in self.jobs)


def composition_key(config_name: str, composed: Sequence[Override]) -> tuple[str, tuple[str, ...]]:
    """The key a sweep's worker keeps a composition by (:class:`pipeline.launch.SweepConfigLoader`):
    the config name and the job's overrides that Hydra has to compose (:func:`split_overrides`:
    the launch's ``hydra.overrides.hydra``, then the job's group choices, additions, deletions)."""
    return config_name, tuple(o.input_line for o in composed)


def composition_file(search_path: Any, key: tuple[str, tuple[str, ...]]) -> str:
    """The file name of ``key``'s composition (:func:`composition_key`) on Hydra's config
    search path ``search_path`` in a launch's shared folder: the same composition of the same
    configs, wherever it was made."""
    where = tuple((element.provider, element.path) for element in search_path.get_path())
    return f"{hashlib.sha256(repr((where, key)).encode()).hexdigest()}.pickle"


def _compose(config_name: str, overrides: list[str]):
    # Hydra's config search path is set up once per process (about 0.1 s each time otherwise,
    # which a 150-job sweep would pay 150 times before starting)
    if not GlobalHydra.instance().is_initialized():
        initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3")
    return compose(config_name, overrides=overrides, return_hydra_config=True)


#: What the planner reads of a job's ``hydra`` node: its folder (``run``, ``sweep``, and what
#: their interpolations may name, ``job`` and ``runtime``), the launcher's workers and the mode.
#: The rest (logging, help, callbacks, the sweeper: about half of a config's nodes) is left
#: out of each job's copy.
PLANNED_HYDRA_KEYS = ("run", "sweep", "launcher", "mode", "job", "runtime")


def _is_conf_group(key: str) -> bool:
    """Whether a key names a config group of conf/ (the planner's test; a worker asks Hydra's
    config repository, :class:`pipeline.launch.SweepConfigLoader`)."""
    return "/" in key or (CONF_DIR / key).is_dir()


def _is_value_override(override: Override, is_group: Callable[[str], bool] = _is_conf_group) -> bool:
    """A plain ``key=value`` of a config value (not a group choice, addition, deletion or
    sweep, and not of Hydra's own config, which is the same for every job of a sweep)."""
    return (override.type == OverrideType.CHANGE and override.package is None and not override.is_hydra_override()
            and not override.is_sweep_override() and not is_group(override.get_key_element()))


def _related(a: str, b: str) -> bool:
    """Whether two config keys are the same or one holds the other."""
    return a == b or a.startswith(f"{b}.") or b.startswith(f"{a}.")


def split_overrides(parsed: list[Override], is_group: Callable[[str], bool] = _is_conf_group,
                    ) -> tuple[list[Override], list[Override]]:
    """A job's overrides as ``(composed, values)``: those Hydra has to compose, and the plain
    values that can be set on a copy of that composition instead, with the same result.

    Hydra composes the group choices first and then applies the other overrides in their
    order; a value is set after all of them instead, so a value on the key of an addition or
    deletion (``+key=...``, ``~key``) stays with the composed ones, in its place.

    Parameters
    ----------
    parsed
        The job's overrides, parsed by Hydra's override parser.
    is_group
        Whether a key names a config group (its override is a choice, composed by Hydra).
    """
    composed: list[Override] = []
    values: list[Override] = []
    edits = [o.get_key_element().lstrip("+~") for o in parsed if o.type != OverrideType.CHANGE]
    for override in parsed:
        key = override.get_key_element()
        if (_is_value_override(override, is_group) and not isinstance(override.value(), (dict, list))
                and not any(_related(key, edit) for edit in edits)):
            values.append(override)
        else:
            composed.append(override)
    return composed, values


def _planned_copy(cfg: DictConfig) -> DictConfig:
    """``cfg`` with only the :data:`PLANNED_HYDRA_KEYS` of its hydra node (same flags)."""
    slim = copy.deepcopy(cfg)
    with read_write(slim.hydra), open_dict(slim.hydra):
        for key in [k for k in slim.hydra.keys() if k not in PLANNED_HYDRA_KEYS]:
            del slim.hydra[key]
    return slim


def _value_node(cfg: DictConfig, key: str) -> ValueNode | None:
    """The existing leaf node at a dotted ``key`` of dicts, or None (a list index, a missing
    key, a container)."""
    node: Any = cfg
    for part in key.split("."):
        node = node._get_node(part, validate_access=False) if isinstance(node, DictConfig) else None
        if node is None:
            return None
    return node if isinstance(node, ValueNode) else None


class Compositions:
    """The composed configs of a sweep's jobs, sharing one composition between jobs that
    differ only in values.

    Jobs of a sweep mostly differ in values (particles, iterations, seed); composing the
    group choices once (Hydra's compose, about 0.15 s) and setting the values gives the same
    config. The job's config is lent out (:meth:`job`) instead of copied: the values are set
    on the one composition of its groups and put back afterwards, since even a copy costs
    7 ms, which the planner of a 1500-job sweep would pay 1500 times. Only values that replace
    a leaf are put back this way; a job with another value (a dict, a list, a new key) gets
    a copy. The composition holds only the part of the hydra node that the planner reads
    (:data:`PLANNED_HYDRA_KEYS`), with the job's own ``hydra.job.override_dirname``; the whole
    composition is kept pickled (:attr:`shared`), for the launch's workers, which would compose
    the same group choices again otherwise.
    """

    def __init__(self, config_name: str, launch: Sequence[str] | None = None, added: Sequence[str] = ()) -> None:
        self.config_name = config_name
        self._parsed: dict[str, Override] = {}
        self._composed: dict[tuple[str, tuple[str, ...]], DictConfig] = {}
        self._parser = OverridesParser.create()
        #: A sweep's overrides of Hydra's own config, as typed, and those Hydra's app adds: its
        #: jobs' ``hydra.overrides.hydra``; None: the compositions are not kept for the workers.
        self._launch = None if launch is None else self.parse(list(launch))
        self._added = self.parse(list(added))
        #: Each whole composition, pickled, by its file name for the workers (:attr:`Plan.compositions`).
        self.shared: dict[str, bytes] = {}

    def parse(self, overrides: list[str]) -> list[Override]:
        """Hydra's parse of the overrides, each string parsed once (a sweep's jobs repeat them)."""
        for line in overrides:
            if line not in self._parsed:
                (self._parsed[line],) = self._parser.parse_overrides([line])
        return [self._parsed[line] for line in overrides]

    @contextlib.contextmanager
    def job(self, overrides: list[str]) -> Iterator[DictConfig]:
        """The composed config of a job with these overrides, valid within the block only."""
        parsed = self.parse(overrides)
        composed, values = split_overrides(parsed)
        # as a worker composes it, where the job's overrides of Hydra's config are the launch's:
        # those as typed (not as the sweeper writes them out again) and Hydra's additions first
        hydras = [o for o in composed if o.is_hydra_override()]
        shared = self._launch is not None and ([o.get_key_element() for o in hydras]
                                               == [o.get_key_element() for o in self._launch])
        if shared:
            composed = [*self._launch, *self._added, *(o for o in composed if not o.is_hydra_override())]
        key = composition_key(self.config_name, composed)
        if key not in self._composed:
            whole = _compose(self.config_name, list(key[1]))
            if shared:
                with contextlib.suppress(pickle.PicklingError, TypeError, AttributeError):
                    search_path = GlobalHydra.instance().config_loader().config_search_path
                    self.shared[composition_file(search_path, key)] = pickle.dumps(
                        whole, protocol=pickle.HIGHEST_PROTOCOL)
            self._composed[key] = _planned_copy(whole)
        cfg = self._composed[key]
        leaves = [_value_node(cfg, o.get_key_element()) for o in values]
        if any(leaf is None for leaf in leaves):
            cfg, leaves = copy.deepcopy(cfg), []  # cannot be put back leaf by leaf
        # the raw values (an interpolation stays one, MISSING stays "???"), put back below
        saved = [(leaf, leaf._value()) for leaf in leaves]
        dirname = cfg.hydra.job.override_dirname
        try:
            ConfigLoaderImpl._apply_overrides_to_config(values, cfg)
            config = cfg.hydra.job.config.override_dirname
            cfg.hydra.job.override_dirname = get_overrides_dirname(
                [o for o in parsed if not o.is_hydra_override()], exclude_keys=list(config.exclude_keys),
                item_sep=config.item_sep, kv_sep=config.kv_sep)
            yield cfg
        finally:
            for leaf, value in reversed(saved):
                leaf._set_value(value)
            cfg.hydra.job.override_dirname = dirname


def _expand(overrides: list[str]) -> list[list[str]]:
    """Every job of a sweep, as Hydra's basic sweeper forms them: its own override parser
    with the config loader (so ``glob`` sees a group's choices) and its own expansion
    (``BasicSweeper.split_arguments``: comma lists, ``range``, ``choice``, ``glob``; a key
    given twice, a preset's ``hydra.sweeper.params`` then the command line, keeps its last
    value). ``interval`` is refused: the basic sweeper cannot enumerate it.
    """
    parser = OverridesParser.create(config_loader=GlobalHydra.instance().config_loader())
    parsed = parser.parse_overrides(overrides)
    for override in parsed:
        if override.is_sweep_override() and not override.is_discrete_sweep():
            raise PlanError(f"{override.input_line}: the basic sweeper enumerates comma lists, range(), "
                            f"choice() and glob(); interval() needs an optimising sweeper (e.g. Optuna's)")
    (jobs,) = BasicSweeper.split_arguments(parsed, None)
    if not jobs:
        raise PlanError(f"the sweep has no jobs (an empty glob or range?): {' '.join(overrides)}")
    return [list(job) for job in jobs]


def plan(command: str, args: list[str], *, on_launcher: Callable[[DictConfig], None] | None = None) -> Plan:
    """Compose and validate every job that ``python -m pipeline <command> <args>`` would run.

    ``on_launcher``, for a sweep, is called with its ``hydra.launcher`` once, at the first job
    that is not up to date by its result and its artefacts' sizes (the checksums are
    :func:`inspect`'s), before the later jobs are composed: the CLI starts the workers there,
    and not for a sweep that has nothing to run.

    Raises
    ------
    PlanError
        With a message naming the offending key or value and the valid choices.
    """
    register_schemas()
    config_name = "evaluate" if command == "evaluate" else "config"
    flag = any(a in ("-m", "--multirun") for a in args)
    overrides = [a for a in args if not a.startswith("-")]
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
        fixed = [o.input_line for o in parsed if not o.is_sweep_override()]
        current = fixed
        base = _compose(config_name, fixed)
        preset_multirun = str(base.hydra.mode) == "RunMode.MULTIRUN"
        multirun = flag or preset_multirun
        _check_launcher(base)
        if not multirun and len(fixed) != len(overrides):
            raise PlanError("sweep values (a,b or range()) need -m: python -m pipeline run -m ...")
        params = base.hydra.sweeper.get("params")
        sweep_params = OmegaConf.to_container(params, resolve=False) if params else {}
        preset = [f"{k}={v}" for k, v in sweep_params.items()] if multirun else []
        jobs = []
        # a sweep's own overrides of Hydra's config, and hydra.mode=MULTIRUN, which Hydra's app
        # adds for -m where the config does not set it; not if the sweep varies one of them
        launch = [o.input_line for o in parsed if o.is_hydra_override()]
        hydra_swept = any(o.is_hydra_override() and o.is_sweep_override() for o in parsed)
        compositions = Compositions(config_name, launch if multirun and not hydra_swept else None,
                                    added=["hydra.mode=MULTIRUN"] if flag and not preset_multirun else [])
        combos = _expand(preset + overrides) if multirun else [overrides]
        disk = 0
        for combo in combos:
            current = combo
            with compositions.job(combo) as cfg:
                job, disk_bytes = _planned_job(cfg, combo, command, multirun, len(combos))
            jobs.append(job)
            disk = max(disk, disk_bytes)
            if multirun and on_launcher is not None and (job.force or not is_up_to_date(job.job_dir, job.config_hash)):
                on_launcher(base.hydra.launcher)
                on_launcher = None
    except PlanError:
        raise
    except Exception as exc:  # noqa: BLE001 - Hydra and OmegaConf errors become one clear message
        raise PlanError(_clean_message(exc, config_name, locals().get("current"))) from exc
    finally:
        GlobalHydra.instance().clear()  # the jobs' own @hydra.main initialises it again
    dirs = [job.job_dir for job in jobs]
    if len(set(dirs)) != len(dirs):
        raise PlanError("two jobs of this sweep would share a folder; vary a key that names the folder")
    root = Path(str(base.hydra.sweep.dir)) if multirun else jobs[0].job_dir.parent
    runner = base.get("runner") or {}
    p = Plan(command, multirun, tuple(jobs), root, float(runner.get("lock_wait", 0.0)),
             int(runner.get("retries", 1)), disk, compositions.shared if multirun else {})
    return inspect(p) if command == "run" else p


def _planned_job(cfg: DictConfig, combo: list[str], command: str, multirun: bool,
                 n_jobs: int) -> tuple[PlannedJob, int]:
    """The :class:`PlannedJob` of a job's composed config and the bytes it writes (estimated;
    0 for evaluate), once validated and checked against the limits (ValueError otherwise)."""
    validate(cfg, command=command)
    disk = 0
    if command == "run":
        disk = limits.check(cfg, parallel=min(_workers(cfg) if multirun else 1, n_jobs)).disk_bytes
    if multirun:
        job_dir = Path(str(cfg.hydra.sweep.dir)) / str(cfg.hydra.sweep.subdir)
    else:
        job_dir = Path(str(cfg.hydra.run.dir))
    config = job_config(cfg)  # once: the hash is of this dict
    return PlannedJob(tuple(combo), job_dir, hash_job_config(config), False,
                      config if command == "run" else {}, bool(cfg.force),
                      command == "run" and cfg.runner.on_conflict == "replace"), disk


def _check_launcher(cfg: Any) -> None:
    """Refuse a launcher whose plugin is not installed (conf/hydra/launcher/ray.yaml composes
    without it, and would fail only once the sweep starts)."""
    target = str(cfg.hydra.launcher.get("_target_") or "")
    module = target.rpartition(".")[0]
    try:
        found = not module.startswith("hydra_plugins.") or importlib.util.find_spec(module) is not None
    except ImportError:
        found = False
    if not found:
        choice = cfg.hydra.runtime.choices.get("hydra/launcher")
        extra = {"ray": " (python -m pip install -e '.[ray]')"}.get(choice, "")
        raise PlanError(f"hydra/launcher={choice} needs the Hydra plugin {module}, which is not installed{extra}")


def _workers(cfg: Any) -> int:
    """Jobs the launcher runs at once (joblib's n_jobs; 1 for launchers without it)."""
    n = cfg.hydra.launcher.get("n_jobs", 1) if "launcher" in cfg.hydra else 1
    n = int(n) if isinstance(n, int) else 1
    return n if n > 0 else max((os.cpu_count() or 1) + 1 + n, 1)


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for key, value in node.items():
            out |= _flat(value, f"{prefix}{key}.")
        return out
    return {prefix[:-1]: node}


def config_difference(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """``key: old -> new`` for every leaf where two job configs differ, sorted by key."""
    a, b = _flat(old), _flat(new)
    # a job config leaves these keys out at the value the results were published with
    neutral, unset = neutral_values(), object()

    def value(config: dict[str, Any], key: str) -> Any:
        return config.get(key, neutral.get(key, unset))

    def shown(config: dict[str, Any], key: str) -> str:
        if key in config:
            return repr(config[key])
        return f"{neutral[key]!r} (default)" if key in neutral else "(unset)"

    return [f"{k}: {shown(a, k)} there, {shown(b, k)} here"
            for k in sorted(set(a) | set(b)) if value(a, k) != value(b, k)]


def inspect(p: Plan) -> Plan:
    """``p`` with each job's folder read: which are up to date (skipped), and a refusal when a
    folder holds a finished result of another config.

    A job's identity is its config hash, and its folder name leaves most keys out: a finished
    result of another config in the folder is never overwritten silently. Only ``force=true``
    or ``runner.on_conflict=replace`` (what the DVC stages use: the earlier version of their
    outputs stays in the DVC cache) replace it; a result that differs in the package version
    only is recomputed (that is what a version bump asks for).

    Raises
    ------
    PlanError
        Naming each such folder, the keys that differ, and the ways out.
    """
    jobs, conflicts = [], []
    for job in p.jobs:
        result = load_result(job.job_dir / "result.json")
        # with checksums, as the job itself checks: a job counted up to date is not launched
        up_to_date = not job.force and is_up_to_date(job.job_dir, job.config_hash, checksum=True, convertible=False)
        if (not up_to_date and not job.force and not job.replace_other_config and result is not None and result.get("status") == "ok"
                and result.get("config_hash") != job.config_hash and isinstance(result.get("config"), dict)):
            diff = config_difference(result["config"], job.config)
            if diff:
                conflicts.append((job.job_dir, diff))
        jobs.append(replace(job, up_to_date=up_to_date))
    if conflicts:
        lines = [f"  {d}: {'; '.join(diff[:4])}{' ...' if len(diff) > 4 else ''}" for d, diff in conflicts[:5]]
        more = f"\n  ... and {len(conflicts) - 5} more" if len(conflicts) > 5 else ""
        raise PlanError(
            f"{len(conflicts)} job folder(s) hold a finished result of another config, which this run "
            f"would overwrite; nothing was run:\n" + "\n".join(lines) + more +
            "\nUse another name=... to keep both, or runner.on_conflict=replace to replace them "
            "(force=true recomputes every job).")
    return replace(p, jobs=tuple(jobs))


_TYPE_WORDS = {"Integer": "an integer", "Float": "a number", "Boolean": "true or false",
               "String": "a string"}


def _valid_keys(config_name: str, parent: str, overrides: list[str]) -> list[str] | None:
    """The keys a config node accepts (for a message); None if it can't be found."""
    try:
        node = _compose(config_name, overrides)
        for part in [p for p in parent.split(".") if p]:
            node = node[part]
        return sorted(str(k) for k in node.keys() if str(k) != "hydra" or parent)
    except Exception:  # noqa: BLE001 - only decorates an error message
        return None


def _clean_message(exc: Exception, config_name: str = "config", overrides: list[str] | None = None) -> str:
    """One readable line naming the key and what it accepts, for Hydra and OmegaConf errors."""
    missing = getattr(exc, "missing_cfg_file", None)
    options = getattr(exc, "options", None)
    if missing and options is not None and "/" in str(missing):
        group, value = str(missing).rsplit("/", 1)
        valid = sorted(o for o in options if not str(o).startswith("base_"))
        return f"{group} must be one of {valid}, got {value!r}"
    inner = exc.__cause__ if isinstance(exc.__cause__, OmegaConfBaseException) else exc
    full_key = getattr(inner, "full_key", None)
    if isinstance(inner, OmegaConfBaseException) and full_key:
        msg = str(getattr(inner, "msg", "") or inner).strip()
        if isinstance(inner, (ConfigAttributeError, ConfigKeyError)):
            parent = full_key.rsplit(".", 1)[0] if "." in full_key else ""
            others = [o for o in overrides or [] if not o.lstrip("+~").startswith(full_key)]
            keys = _valid_keys(config_name, parent, others)
            where = f"{parent}" if parent else "the top level"
            return (f"{full_key} is not a config key" +
                    (f"; valid keys at {where}: {keys}" if keys is not None else f": {msg.splitlines()[0]}"))
        if isinstance(inner, ValidationError):
            value = re.search(r"^Value '(.*?)' of type", msg)
            kind = re.search(r"could not be converted to (\w+)", msg)
            if kind:
                want = _TYPE_WORDS.get(kind.group(1), kind.group(1))
                got = f", got {value.group(1)!r}" if value else ""
                return f"{full_key} must be {want}{got}"
            if "is not a valid bool" in msg:
                got = re.search(r"Value '(.*?)' is not", msg)
                return f"{full_key} must be true or false" + (f", got {got.group(1)!r}" if got else "")
            if "is not a ListConfig" in msg:
                return f"{full_key} must be a list of numbers, e.g. {full_key}=[1.0,2.0]"
        return f"{full_key}: {msg.splitlines()[0]}"
    text = str(exc).strip()
    cause = exc.__cause__
    if cause is not None and str(cause).strip() and str(cause).strip() not in text:
        text = f"{text}\n{str(cause).strip()}"
    return text


def write_manifest(p: Plan, args: list[str]) -> Path:
    """Write ``sweep.json`` into the sweep folder: its command line and its jobs (folder
    relative to the sweep folder -> config hash). Tables, figures and the report count these
    jobs only, so folders an earlier sweep left under the same name never mix in. The file
    depends on the sweep alone (no times), so an unchanged sweep leaves it byte-identical."""
    jobs = {os.path.relpath(job.job_dir, p.root): job.config_hash for job in p.jobs}
    payload = {"command": f"python -m pipeline {p.command}", "overrides": list(args), "jobs": jobs}
    path = p.root / MANIFEST_FILE
    text = json.dumps(payload, indent=1, sort_keys=True) + "\n"
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        atomic_write_text(path, text)
    return path


def write_plan(p: Plan) -> Path:
    """Record the sweep's job folders and config hashes for progress lines; returns the file."""
    p.root.mkdir(parents=True, exist_ok=True)
    path = p.root / PLAN_FILE
    payload = {"started": time.time(), "pid": os.getpid(),
               "jobs": [{"dir": str(job.job_dir), "config_hash": job.config_hash,
                         "up_to_date": job.up_to_date} for job in p.jobs]}
    atomic_write_text(path, json.dumps(payload))
    return path


def summarise(p: Plan, elapsed: float, since: float | None = None) -> tuple[str, int]:
    """A closing summary of the sweep and the exit status (1 if any job failed or is missing).

    A job counts as done only if its ``result.json`` is valid and of this job's config hash;
    as computed when it finished after ``since`` (epoch s; default: the plan's count of jobs
    to run, by the artefacts' sizes; the jobs also check checksums before they skip).
    """
    ok = failed = missing = fresh = 0
    failures = []
    for job in p.jobs:
        result = load_result(job.job_dir / "result.json")
        if result is None or result.get("config_hash") != job.config_hash:
            missing += 1
            failures.append(f"  missing: {job.job_dir}" + ("" if result is None else " (stale result of another config)"))
        elif result["status"] != "ok":
            failed += 1
            failures.append(f"  failed: {job.job_dir}: {result.get('error')}")
        else:
            ok += 1
            if result.get("attempt_errors"):
                failures.append(f"  retried: {job.job_dir}: {'; '.join(result['attempt_errors'])}")
        if result is not None and since is not None and isinstance(result.get("finished_at"), (int, float)):
            fresh += result["finished_at"] >= since and result.get("config_hash") == job.config_hash
    computed = fresh if since is not None else max(ok + failed - p.skipped, 0)
    skipped = ok + failed - computed if since is not None else p.skipped
    lines = [f"{len(p.jobs)} jobs in {p.root}: {ok} ok, {failed} failed, {missing} missing "
             f"({skipped} skipped as up to date, {computed} computed); elapsed {elapsed:.1f} s", *failures]
    if failed or missing:
        lines.append(f"sweep incomplete: {failed} failed and {missing} missing of {len(p.jobs)} jobs")
    return "\n".join(lines), int(failed + missing > 0)
