"""Hydra callbacks of the pipeline's jobs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf
from omegaconf._utils import OmegaConfDumper, get_omega_conf_dumper

#: Where a job's Hydra record lives (Hydra's own default ``hydra.output_subdir``).
OUTPUT_SUBDIR = ".hydra"


if getattr(yaml, "__with_libyaml__", False):
    class _LibyamlOmegaConfDumper(yaml.CDumper):
        """OmegaConf's YAML dumper (its quoting of strings that read as numbers or booleans) on
        libyaml's emitter: the same text as ``OmegaConf.to_yaml``, in a third of the time
        (4 ms instead of 14 for a job's ``hydra.yaml``)."""

    _LibyamlOmegaConfDumper.add_representer(str, OmegaConfDumper.str_representer)
    _DUMPER: type = _LibyamlOmegaConfDumper
else:
    _DUMPER = get_omega_conf_dumper()


def _save_config(cfg: Any, filename: str, output_dir: Path) -> None:
    """``hydra.core.utils._save_config``: ``OmegaConf.to_yaml(cfg)`` into ``output_dir/filename``."""
    container = OmegaConf.to_container(cfg, resolve=False, enum_to_str=True)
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
        if not evaluating and not config.get("force") and is_up_to_date(out, config_hash(config)):
            return
        # The files of Hydra's run_job, from configs that are only read: a masked copy of the
        # job's keys instead of a deep copy of all of it less hydra, and the Hydra config itself
        # instead of a deep copy (about 20 ms a job less, for the same YAML)
        task_cfg = OmegaConf.masked_copy(config, [key for key in config.keys() if key != "hydra"])
        hydra_output = out / OUTPUT_SUBDIR
        _save_config(task_cfg, "config.yaml", hydra_output)
        _save_config(HydraConfig.instance().cfg, "hydra.yaml", hydra_output)
        _save_config(config.hydra.overrides.task, "overrides.yaml", hydra_output)
