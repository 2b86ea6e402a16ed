"""Reading a job's result.json back, and deciding whether it can be trusted."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

REQUIRED_KEYS = (
    "controller", "algo", "variant", "particles", "iterations", "disturbance", "seed", "bounds",
    "best_gains", "best_sse", "metrics", "history", "evaluations", "diverged_evaluations",
    "wall_time_s", "version", "config_hash", "status",
)
JOB_FILES = ("result.json", "trajectory.parquet", "recording.rrd")


def load_result(path: str | Path) -> dict[str, Any] | None:
    """The parsed result, or ``None`` if it is missing, truncated, corrupt or incomplete."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or any(key not in data for key in REQUIRED_KEYS):
        return None
    return data


def is_up_to_date(job_dir: str | Path, config_hash: str) -> bool:
    """True if the job folder holds a finished, valid result of exactly this config."""
    job_dir = Path(job_dir)
    result = load_result(job_dir / "result.json")
    return (
        result is not None
        and result.get("status") == "ok"
        and result.get("config_hash") == config_hash
        and all((job_dir / name).is_file() for name in JOB_FILES)
    )
