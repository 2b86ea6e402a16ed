"""Hydra callbacks of the pipeline's jobs."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import yaml
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf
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


def _save_config(container: Any, filename: str, output_dir: Path) -> None:
    """``hydra.core.utils._save_config``: the YAML ``OmegaConf.to_yaml`` gives of the config
    that ``container`` is the unresolved container of, into ``output_dir/filename``."""
    text = yaml.dump(container, default_flow_style=False, allow_unicode=True, sort_keys=False, Dumper=_DUMPER)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / filename).write_text(text, encoding="utf-8")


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
        # task's overrides), from one container of the config: the same YAML, without copying
        # the config (about 30 ms a job less). The Hydra config is the config's hydra node, with
        # the job's output folder that HydraConfig has too.
        job = OmegaConf.to_container(config, resolve=False, enum_to_str=True)
        hydra = job.pop("hydra")
        hydra_output = out / OUTPUT_SUBDIR
        _save_config(job, "config.yaml", hydra_output)
        _save_config({"hydra": hydra}, "hydra.yaml", hydra_output)
        _save_config(hydra["overrides"]["task"], "overrides.yaml", hydra_output)
