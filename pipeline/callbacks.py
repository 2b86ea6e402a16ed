"""Hydra callbacks of the pipeline's jobs."""

from __future__ import annotations

import functools
from enum import Enum
from pathlib import Path
from typing import Any

import yaml
from hydra.experimental.callback import Callback
from omegaconf import Container, DictConfig, OmegaConf
from omegaconf._utils import get_omega_conf_dumper, is_float, is_int, yaml_is_bool

#: Where a job's Hydra record lives (Hydra's own default ``hydra.output_subdir``).
OUTPUT_SUBDIR = ".hydra"


@functools.lru_cache(maxsize=4096)
def _quoted(text: str) -> bool:
    """OmegaConf's test for a string it quotes (one that reads as a boolean or a number),
    remembered: a sweep's records repeat the same strings, and the test raises and catches
    two exceptions for every string that is neither."""
    return yaml_is_bool(text) or is_int(text) or is_float(text)


def _str_representer(dumper: yaml.Dumper, data: str) -> yaml.ScalarNode:
    """``OmegaConfDumper.str_representer``, with :func:`_quoted`."""
    return dumper.represent_scalar(yaml.resolver.BaseResolver.DEFAULT_SCALAR_TAG, data,
                                   style="'" if _quoted(data) else None)


if getattr(yaml, "__with_libyaml__", False):
    class _LibyamlOmegaConfDumper(yaml.CDumper):
        """OmegaConf's YAML dumper (its quoting of strings that read as numbers or booleans) on
        libyaml's emitter: the same text as ``OmegaConf.to_yaml``, in a tenth of the time
        (1.2 ms instead of 14 for a job's ``hydra.yaml``, from its container)."""

    _LibyamlOmegaConfDumper.add_representer(str, _str_representer)
    _DUMPER: type = _LibyamlOmegaConfDumper
else:
    _DUMPER = get_omega_conf_dumper()


def _yaml(container: Any) -> str:
    """The YAML ``OmegaConf.to_yaml`` gives of the config that ``container`` is the unresolved
    container of."""
    return yaml.dump(container, default_flow_style=False, allow_unicode=True, sort_keys=False, Dumper=_DUMPER)


def _save_config(container: Any, filename: str, output_dir: Path) -> None:
    """``hydra.core.utils._save_config``: :func:`_yaml` of ``container`` into ``output_dir/filename``."""
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / filename).write_text(_yaml(container), encoding="utf-8")


#: The keys of a job's hydra node that its launch writes (its overrides, ``hydra.job``,
#: ``hydra.runtime``); the others are its composition's, the same in every job made of it.
LAUNCH_WRITTEN_KEYS = frozenset({"overrides", "job", "runtime"})
#: The YAML of the other keys of the hydra node, ``hydra.yaml``'s lines of each, by the
#: composition (:func:`offer_record`) and key: this process's, for the launch it last recorded.
_composition_text: dict[tuple[Any, str], str] = {}
_text_launch: list[Any] = [None]
#: What the next record of a job config itself may use (:func:`offer_record`), by its kind.
_offers: dict[str, tuple[DictConfig, Any]] = {}


def offer_record(config: DictConfig, *, task: DictConfig | None = None, composition: Any = None) -> None:
    """Say what the record of the job config ``config`` (the next one, of that very object)
    may use instead of converting the whole config again: its ``task`` config (Hydra's copy of
    its keys less ``hydra``, which Hydra's own ``config.yaml`` is of), and ``composition``, a
    token (hashable, of one launch: ``(launch, key)``) of the composition ``config`` was copied
    from, whose hydra keys other than :data:`LAUNCH_WRITTEN_KEYS` it has as they were there."""
    if task is not None:
        _offers["task"] = (config, task)
    if composition is not None:
        _offers["composition"] = (config, composition)


def _offered(kind: str, config: DictConfig) -> Any:
    offer = _offers.pop(kind, None)
    return offer[1] if offer is not None and offer[0] is config else None


def _container(node: Any) -> Any:
    """``OmegaConf.to_container``'s value for ``node`` (unresolved, enums by name)."""
    if isinstance(node, Container):
        return OmegaConf.to_container(node, resolve=False, enum_to_str=True)
    value = node._value()
    return value.name if isinstance(value, Enum) else value


def _hydra_yaml(config: DictConfig, composition: Any) -> str:
    """``hydra.yaml``'s text for the job config ``config`` copied from ``composition``: the
    block of each key of the hydra node, those the composition's jobs share made once."""
    if _text_launch[0] != composition[0]:  # another launch's: the config files may have changed
        _composition_text.clear()
        _text_launch[0] = composition[0]
    hydra = config.hydra
    blocks = ["hydra:\n"]
    for key in hydra.keys():
        shared = key not in LAUNCH_WRITTEN_KEYS
        block = _composition_text.get((composition, key)) if shared else None
        if block is None:
            # a block-style mapping's YAML is its entries' one after the other
            block = _yaml({"hydra": {key: _container(hydra._get_node(key))}})[len("hydra:\n"):]
            if shared:
                _composition_text[(composition, key)] = block
        blocks.append(block)
    return "".join(blocks)


class RecordJobConfig(Callback):
    """Hydra's record of a job (``.hydra/config.yaml``, ``hydra.yaml``, ``overrides.yaml``),
    written only for a job that will compute.

    With ``hydra.output_subdir: null`` Hydra writes nothing itself; this callback writes the
    same three files, except for a job that is up to date: it will be skipped, and its
    ``.hydra/`` must keep describing the run that made its ``result.json``.
    """

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        from .config import config_hash
        from .results import is_up_to_date

        out = Path(str(config.hydra.runtime.output_dir))
        evaluating = config.get("gains") is not None
        # the hash (1 ms) only where there is a result it could be up to date with
        if (not evaluating and not config.get("force") and (out / "result.json").is_file()
                and is_up_to_date(out, config_hash(config))):
            return
        # The files of Hydra's run_job (its deep copy of the job's keys, the Hydra config, the
        # task's overrides), without copying the config (about 30 ms a job less): from the task
        # config the job has anyway, and the hydra node key by key, the keys that all jobs of a
        # composition share written out once. The Hydra config is the config's hydra node, with
        # the job's output folder that HydraConfig has too.
        task, composition = _offered("task", config), _offered("composition", config)
        job = _container(config if task is None else task)
        hydra = job.pop("hydra", None)
        if composition is None:
            hydra_text = _yaml({"hydra": _container(config.hydra) if hydra is None else hydra})
        else:
            hydra_text = _hydra_yaml(config, composition)
        hydra_output = out / OUTPUT_SUBDIR
        _save_config(job, "config.yaml", hydra_output)
        (hydra_output / "hydra.yaml").write_text(hydra_text, encoding="utf-8")
        _save_config(_container(config.hydra.overrides.task), "overrides.yaml", hydra_output)
