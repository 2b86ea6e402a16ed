"""Hydra callbacks of the pipeline's jobs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import _save_config
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

#: Where a job's Hydra record lives (Hydra's own default ``hydra.output_subdir``).
OUTPUT_SUBDIR = ".hydra"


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
