"""Reading a job's result.json back, deciding whether it can be trusted, and writing (or
bringing up to date) the artefacts beside it.

Artefact formats (``result["artefact_format"]``; a result without the key is format 1):

1. ``trajectory.parquet``: every column float64, snappy; ``recording.rrd``: every sample of
   each trajectory signal on its own entity, the optimiser in a chunk per 200 ms batcher tick
   (a default job's folder: 2.2 MB).
2. ``trajectory.parquet``: ``t`` float64, the signals float32, zstd on byte-stream-split
   values (:func:`write_trajectory`); ``recording.rrd``: the trajectory on one entity,
   thinned to within 1e-5 of each signal's range, the optimiser in a chunk per entity (see
   :mod:`pipeline.recording`); a default job's folder: 0.42 MB (a chattering CSMC job's up
   to 0.8 MB).
3. ``trajectory.parquet`` as in format 2; ``recording.rrd`` laid out for the viewer
   (:mod:`pipeline.recording`): u_demand and z in the trajectory's batch, the +-u_max lines,
   min/max aggregation, a tab per timeline opening on ``sim_time``, paused; the population
   as fractions of the search box on unit squares, the cost as log10, the best gains as box
   fractions; the job's document and recording properties.

:func:`migrate_artefacts` turns format 1 or 2 into 3 without recomputing.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .io import atomic_path, atomic_write_json

REQUIRED_KEYS = (
    "controller", "algo", "variant", "particles", "iterations", "disturbance", "seed", "bounds",
    "best_gains", "best_sse", "metrics", "history", "evaluations", "diverged_evaluations",
    "wall_time_s", "version", "config_hash", "status",
)
JOB_FILES = ("result.json", "trajectory.parquet", "recording.rrd")
#: The files whose size and SHA-256 a result records (``files``): what resume checks.
ARTEFACTS = ("trajectory.parquet", "recording.rrd")
#: The format today's jobs write their artefacts in (see the module's docstring).
ARTEFACT_FORMAT = 3
#: Trajectory columns kept in float64: the sample times, exact on the sampling grid.
#: Every other signal is stored in float32: its rounding (6e-8 relative) is far below the
#: integrator's accuracy (``solver.rtol`` 1e-5, 1e-6 between a digital controller's samples),
#: and the SSE summed from the stored ``e`` agrees with ``nominal_sse`` to about 1e-8.
TRAJECTORY_FLOAT64 = ("t",)
#: How ``trajectory.parquet`` is written: zstd on byte-stream-split floats (the bytes of
#: each value position stored together, which a smooth signal's high bytes compress well).
PARQUET_OPTIONS: dict[str, Any] = {"compression": "zstd", "compression_level": 9,
                                   "use_dictionary": False, "use_byte_stream_split": True}


def load_result(path: str | Path) -> dict[str, Any] | None:
    """The parsed result, or ``None`` if it is missing, truncated, corrupt or incomplete."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or any(key not in data for key in REQUIRED_KEYS):
        return None
    return data


def file_record(path: str | Path) -> dict[str, Any]:
    """``{"bytes": size, "sha256": hex digest}`` of a file."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
            size += len(chunk)
    return {"bytes": size, "sha256": digest.hexdigest()}


def artefact_problem(job_dir: str | Path, result: dict[str, Any], *, checksum: bool) -> str | None:
    """Why a finished job's artefacts can't be trusted, or None.

    Each file of :data:`ARTEFACTS` must exist with the size ``result["files"]`` recorded
    and, with ``checksum``, the same SHA-256. A result written before ``files`` existed is
    judged by existence and non-zero size only.
    """
    job_dir = Path(job_dir)
    recorded = result.get("files")
    for name in ARTEFACTS:
        path = job_dir / name
        try:
            size = path.stat().st_size
        except OSError:
            return f"{name} is missing"
        if not isinstance(recorded, dict):
            if size == 0:
                return f"{name} is empty"
            continue
        want = recorded.get(name)
        if not isinstance(want, dict) or want.get("bytes") != size:
            return f"{name} has {size} bytes, the result recorded {want.get('bytes') if isinstance(want, dict) else 'none'}"
        if checksum and file_record(path)["sha256"] != want.get("sha256"):
            return f"{name} does not match the checksum its result recorded"
    return None


def is_up_to_date(job_dir: str | Path, config_hash: str, *, checksum: bool = False,
                  convertible: bool | None = None) -> bool:
    """True if the job folder holds a finished, valid result of exactly this config.

    Its artefacts must be present with the sizes its result recorded; with ``checksum`` also
    with the same SHA-256 (what a job checks before it skips, and a sweep's plan, which does
    not launch the jobs it finds up to date). With ``convertible`` (by default: with
    ``checksum``) artefacts of an earlier :data:`ARTEFACT_FORMAT` count too, since the job
    converts them when it skips (:func:`migrate_artefacts`); a sweep's plan passes False, so
    that the sweep launches such a job rather than leave its artefacts in the old format.
    """
    job_dir = Path(job_dir)
    result = load_result(job_dir / "result.json")
    return (
        result is not None
        and result.get("status") == "ok"
        and result.get("config_hash") == config_hash
        and ((checksum if convertible is None else convertible) or artefact_format(result) >= ARTEFACT_FORMAT)
        and artefact_problem(job_dir, result, checksum=checksum) is None
    )


def artefact_format(result: dict[str, Any]) -> int:
    """The format of a result's artefacts (1 for a result written before formats were marked)."""
    value = result.get("artefact_format", 1)
    return value if isinstance(value, int) and not isinstance(value, bool) else 1


def write_trajectory(frame: Any, path: str | Path) -> None:
    """Write a trajectory DataFrame (``eha.Trajectory.to_pandas()``) as ``trajectory.parquet``
    in the current format: the columns of :data:`TRAJECTORY_FLOAT64` as float64, every other
    float column as float32 (kept float64 should a finite value not fit a float32), with
    :data:`PARQUET_OPTIONS`. Not atomic: write to a temporary path (``pipeline.io.atomic_path``).
    """
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {}
    for name in frame.columns:
        values = frame[name].to_numpy()
        if values.dtype.kind == "f" and name not in TRAJECTORY_FLOAT64:
            with np.errstate(over="ignore"):
                narrow = values.astype(np.float32)
            if np.array_equal(np.isfinite(narrow), np.isfinite(values)):
                values = narrow
        elif values.dtype.kind == "f":
            values = values.astype(np.float64)
        columns[name] = pa.array(values)
    table = pa.table(columns)
    meta = {b"eha:artefact_format": str(ARTEFACT_FORMAT).encode()}
    pq.write_table(table.replace_schema_metadata(meta), path, **PARQUET_OPTIONS)


class UnreadableArtefact(RuntimeError):
    """An artefact of the earlier format could not be read, so it cannot be converted."""


def migrate_artefacts(job_dir: str | Path, result: dict[str, Any], *,
                      gain_names: Sequence[str] | None = None, bounds: Any = None) -> dict[str, Any]:
    """Rewrite a finished job's artefacts of an earlier format in today's, and return its
    result with the new ``files`` and ``artefact_format`` (also written to result.json).

    Nothing is recomputed: the new ``trajectory.parquet`` is the old one's samples in
    today's types and compression (:func:`write_trajectory`); the new ``recording.rrd`` is
    the old one's optimiser data logged again in today's layout (the population's positions
    normalised with the result's ``bounds``), with the trajectory logged again from the old
    parquet's samples, and the job's document and properties from ``result``
    (:func:`pipeline.recording.rebuild_recording`). Both new files are
    written to temporary files first and renamed into place only once both are whole, then
    result.json is rewritten. Killed between the renames and result.json, the job's
    checksums no longer match and the job is computed again (with the same result); no file
    is ever left half-written.

    Parameters
    ----------
    job_dir : str or os.PathLike
        The job's folder.
    result : dict
        Its parsed result.json (``status`` ok).
    gain_names, bounds
        The gains in the recorder's order and their ``(d, 2)`` bounds; by default the
        result's ``gain_names`` and ``bounds``.

    Raises
    ------
    UnreadableArtefact
        When the old parquet or recording does not read (nothing is written).
    OSError, pipeline.recording.RecordingError
        When the new files cannot be written (the old ones are left as they were).
    """
    import numpy as np
    import pandas as pd

    from .recording import TRAJECTORY_SERIES, RecordingError, read_optimiser_record, rebuild_recording

    job_dir = Path(job_dir)
    names = list(gain_names if gain_names is not None else result["gain_names"])
    if bounds is None and isinstance(result.get("bounds"), dict):
        bounds = np.array([result["bounds"][g] for g in names], dtype=float)
    parquet, rrd = job_dir / "trajectory.parquet", job_dir / "recording.rrd"
    try:
        frame = pd.read_parquet(parquet)
    except Exception as exc:  # noqa: BLE001 - pyarrow raises many kinds for a damaged file
        raise UnreadableArtefact(f"{parquet} does not read: {exc}") from exc
    try:
        record = read_optimiser_record(rrd, names)
    except (OSError, RecordingError) as exc:
        raise UnreadableArtefact(str(exc)) from exc
    trajectory = {name: frame[name].to_numpy(dtype=float)
                  for name in ("t", *TRAJECTORY_SERIES) if name in frame.columns}
    with atomic_path(parquet) as new_parquet, atomic_path(rrd) as new_rrd:
        write_trajectory(frame, new_parquet)
        rebuild_recording(record, new_rrd, trajectory=trajectory, gain_names=names, bounds=bounds,
                          recording_name=job_dir.name, result=result)
    migrated = result | {"files": {name: file_record(job_dir / name) for name in ARTEFACTS},
                         "artefact_format": ARTEFACT_FORMAT}
    atomic_write_json(job_dir / "result.json", migrated)
    return migrated
